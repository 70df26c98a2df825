!> api_io: f2py surface of the dump reader/writer (dump_io), for tests from Python.
!>
!> Plain external subroutines with scalar arguments only. `fcomm` is a Fortran MPI
!> communicator handle (mpi4py: comm.py2f()); both calls are collective over it.
!> They leave the restart state allocated in module state.

!> Read `infile` (read_restart) and write it back to `outfile` with `realsize`-byte
!> reals (dump). The dump's own header values (NNOPT, HMIN, ..., NGRAVRAD, SOL) are
!> copied into params first, so a 4-byte round trip of any legacy dump is byte-exact.
!> This changes the run parameters of the calling process: a test helper, not for runs.
!> ierr = 0 on success, otherwise errmsg holds a one-line message naming the file.
subroutine sc_dump_roundtrip(fcomm, infile, outfile, realsize, ierr, errmsg)
  use mpi, only: MPI_Bcast, MPI_INTEGER, MPI_CHARACTER
  use parallel, only: parallel_init, comm, nprocs
  use params, only: tf, dtout, gam, nnopt, nav, alpha, beta, eta2, ngr, &
       xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, &
       hmin, hmax, nrelax, trelax, sep0, ngravrad, sol
  use dump_io, only: read_restart, dump, dump_hdr_i, dump_hdr_r
  implicit none
  integer, intent(in) :: fcomm
  character(len=*), intent(in) :: infile, outfile
  integer, intent(in) :: realsize
  integer, intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  integer :: mpierr
  !f2py intent(in) fcomm, infile, outfile, realsize
  !f2py intent(out) ierr, errmsg

  call parallel_init(fcomm)
  call read_restart(infile, ierr, errmsg)
  if (ierr /= 0) return
  nnopt = dump_hdr_i(2); nav = dump_hdr_i(6); ngr = dump_hdr_i(7)
  nrelax = dump_hdr_i(8); ngravrad = dump_hdr_i(10)
  hmin = dump_hdr_r(1); hmax = dump_hdr_r(2); gam = dump_hdr_r(3); sep0 = dump_hdr_r(4)
  tf = dump_hdr_r(5); dtout = dump_hdr_r(6)
  alpha = dump_hdr_r(8); beta = dump_hdr_r(9); eta2 = dump_hdr_r(10)
  xgrmin = dump_hdr_r(11); xgrmax = dump_hdr_r(12); ygrmin = dump_hdr_r(13)
  ygrmax = dump_hdr_r(14); zgrmin = dump_hdr_r(15); zgrmax = dump_hdr_r(16)
  xgrlim = dump_hdr_r(17); ygrlim = dump_hdr_r(18); zgrlim = dump_hdr_r(19)
  trelax = dump_hdr_r(20); sol = dump_hdr_r(21)
  call dump(outfile, realsize, ierr, errmsg)
  ! dump writes on rank 0 only; share its outcome so every rank returns the same.
  if (nprocs > 1) then
    call MPI_Bcast(ierr, 1, MPI_INTEGER, 0, comm, mpierr)
    call MPI_Bcast(errmsg, len(errmsg), MPI_CHARACTER, 0, comm, mpierr)
  end if
end subroutine sc_dump_roundtrip

!> Read `infile` (read_restart) and return its N, NLEFT, NIT, NOUT and T.
!> ierr = 0 on success, otherwise errmsg holds a one-line message naming the file.
subroutine sc_read_restart_info(fcomm, infile, n, nleft, nit, nout, t, ierr, errmsg)
  use parallel, only: parallel_init
  use state, only: s_npart => npart, s_nleft => nleft, s_nit => nit, s_nout => nout, s_t => t
  use dump_io, only: read_restart
  implicit none
  integer, intent(in) :: fcomm
  character(len=*), intent(in) :: infile
  integer, intent(out) :: n, nleft, nit, nout
  double precision, intent(out) :: t   ! not real(dp): f2py must see a plain double
  integer, intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(in) fcomm, infile
  !f2py intent(out) n, nleft, nit, nout, t, ierr, errmsg

  call parallel_init(fcomm)
  n = 0; nleft = 0; nit = 0; nout = 0; t = 0
  call read_restart(infile, ierr, errmsg)
  if (ierr /= 0) return
  n = s_npart
  nleft = s_nleft
  nit = s_nit
  nout = s_nout
  t = s_t
end subroutine sc_read_restart_info
