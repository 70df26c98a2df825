!> api_gravity: the f2py surface of the gravity solver (plain external subroutines with
!> explicit-shape arguments; part of the extension starcrash._core).
!>
!>   sc_qgrav              QGRAV (spec §6) through gravity_fft, planning on first use
!>   sc_qgrav_release      free the FFT plans and buffers
!>   sc_direct_gravity     O(N^2) Plummer-softened direct summation (reference for tests)
!>   sc_gravity_comm_world MPI_COMM_WORLD as a Fortran handle (+ rank, size), initialising MPI
!>                         if needed (for callers without mpi4py; with it use comm.py2f())
!>   sc_gravity_finalize   MPI_Finalize if this process is still inside MPI
!> Run-time parameters: NGRAV, NGR, the box, SELFCORR (params%gravself), VERBOSE.

!> QGRAV on the communicator handle fcomm with NGRAV mass nodes per dimension.
!> ngr and box come back updated (NGR > 1 moves the box; 21 -> 1, 29x -> 9x).
!> selfcorr, verbose: 0 or 1. Collective: every rank passes the same particles.
subroutine sc_qgrav(fcomm, ngrav, n, x, y, z, am, ngr, box, t, selfcorr, gx, gy, gz, grpot, &
     npout, verbose)
  use kinds, only: dp
  use gravity_fft, only: qgrav_setup, qgrav, qgrav_is_setup
  implicit none
  integer,  intent(in)    :: fcomm, ngrav, n
  real(dp), intent(in)    :: x(n), y(n), z(n), am(n)
  integer,  intent(inout) :: ngr
  real(dp), intent(inout) :: box(9)
  real(dp), intent(in)    :: t
  integer,  intent(in)    :: selfcorr
  real(dp), intent(out)   :: gx(n), gy(n), gz(n), grpot(n)
  integer,  intent(out)   :: npout
  integer,  intent(in)    :: verbose
!f2py intent(in) fcomm, ngrav, x, y, z, am, t, selfcorr
!f2py integer intent(hide), depend(x) :: n = len(x)
!f2py intent(in,out) ngr, box
!f2py intent(out) gx, gy, gz, grpot, npout
!f2py integer optional, intent(in) :: verbose = 0
  if (.not. qgrav_is_setup(fcomm, ngrav)) call qgrav_setup(fcomm, ngrav)
  call qgrav(n, x, y, z, am, ngr, box, t, gx, gy, gz, grpot, npout, selfcorr /= 0, &
       verbose /= 0)
end subroutine sc_qgrav

!> Free the gravity plans and buffers (collective); the next sc_qgrav plans again.
subroutine sc_qgrav_release()
  use gravity_fft, only: qgrav_release
  implicit none
  call qgrav_release()
end subroutine sc_qgrav_release

!> Direct summation with Plummer softening eps (G = 1), the particle itself excluded:
!>   pot_i = -sum_j m_j / sqrt(r_ij^2 + eps^2),  g_i = -sum_j m_j r_ij / (r_ij^2 + eps^2)^1.5
!> with r_ij = r_i - r_j. Serial O(N^2); for tests only.
subroutine sc_direct_gravity(n, x, y, z, am, eps, gx, gy, gz, pot)
  use kinds, only: dp
  implicit none
  integer,  intent(in)  :: n
  real(dp), intent(in)  :: x(n), y(n), z(n), am(n), eps
  real(dp), intent(out) :: gx(n), gy(n), gz(n), pot(n)
!f2py intent(in) x, y, z, am, eps
!f2py integer intent(hide), depend(x) :: n = len(x)
!f2py intent(out) gx, gy, gz, pot
  integer :: i, j
  real(dp) :: dx, dy, dz, r2, rinv, rinv3, e2
  e2 = eps * eps
  gx = 0.0_dp
  gy = 0.0_dp
  gz = 0.0_dp
  pot = 0.0_dp
  do i = 1, n
    do j = 1, n
      if (j == i) cycle
      dx = x(i) - x(j)
      dy = y(i) - y(j)
      dz = z(i) - z(j)
      r2 = dx * dx + dy * dy + dz * dz + e2
      rinv = 1.0_dp / sqrt(r2)
      rinv3 = rinv * rinv * rinv
      pot(i) = pot(i) - am(j) * rinv
      gx(i) = gx(i) - am(j) * dx * rinv3
      gy(i) = gy(i) - am(j) * dy * rinv3
      gz(i) = gz(i) - am(j) * dz * rinv3
    end do
  end do
end subroutine sc_direct_gravity

!> MPI_COMM_WORLD as a Fortran handle, with this process's rank and the size; initialises
!> MPI (singleton when not under mpirun) if nobody did yet.
subroutine sc_gravity_comm_world(fcomm, rank, size)
  use mpi, only: MPI_COMM_WORLD, MPI_THREAD_FUNNELED, MPI_Initialized, MPI_Init_thread, &
       MPI_Comm_rank, MPI_Comm_size
  implicit none
  integer, intent(out) :: fcomm, rank, size
!f2py intent(out) fcomm, rank, size
  logical :: up
  integer :: ierr, provided
  call MPI_Initialized(up, ierr)
  if (.not. up) call MPI_Init_thread(MPI_THREAD_FUNNELED, provided, ierr)
  fcomm = MPI_COMM_WORLD
  call MPI_Comm_rank(fcomm, rank, ierr)
  call MPI_Comm_size(fcomm, size, ierr)
end subroutine sc_gravity_comm_world

!> Release the gravity buffers and end MPI, unless MPI was never started or is finished.
subroutine sc_gravity_finalize()
  use mpi, only: MPI_Initialized, MPI_Finalized, MPI_Finalize
  use gravity_fft, only: qgrav_release
  implicit none
  logical :: up, down
  integer :: ierr
  call MPI_Initialized(up, ierr)
  call MPI_Finalized(down, ierr)
  if (up .and. .not. down) then
    call qgrav_release()
    call MPI_Finalize(ierr)
  end if
end subroutine sc_gravity_finalize

!> Self-gravity of the run (forces%gravity: QGRAV, or for NGRADH = 1 the kernel-softened
!> gravity of module gravity_short) on the loaded particles, after sc_nene_rhos; planning the
!> mesh on first use. rs: the split scale of NGRADH = 1 (0 otherwise). Collective.
subroutine sc_self_gravity(fcomm, n, gx, gy, gz, grpot, npout, rs)
  use kinds, only: dp
  use params, only: ngrav, ngradh
  use state, only: sgx => gx, sgy => gy, sgz => gz, spot => grpot
  use gravity_fft, only: qgrav_setup, qgrav_is_setup
  use forces, only: gravity, npout_grav
  use gravity_short, only: rs_last
  implicit none
  integer, intent(in) :: fcomm, n
  real(dp), intent(out) :: gx(n), gy(n), gz(n), grpot(n), rs
  integer, intent(out) :: npout
  !f2py intent(out) gx, gy, gz, grpot, npout, rs
  if (.not. qgrav_is_setup(fcomm, ngrav)) call qgrav_setup(fcomm, ngrav)
  call gravity()
  gx = sgx(1:n); gy = sgy(1:n); gz = sgz(1:n); grpot = spot(1:n)
  npout = npout_grav
  rs = 0
  if (ngradh == 1) rs = rs_last
end subroutine sc_self_gravity

!> The kernel-softened pair potential phi(r, h) and dphi/dr of NKERNEL = nk (module
!> gravity_short's tables; G = 1, unit masses).
subroutine sc_softened_pair(n, nk, r, h, phir, dphir)
  use kinds, only: dp
  use params, only: nkernel
  use gravity_short, only: softened_pair
  implicit none
  integer, intent(in) :: n, nk
  real(dp), intent(in) :: r(n), h
  real(dp), intent(out) :: phir(n), dphir(n)
  !f2py intent(out) phir, dphir
  integer :: i, keep
  keep = nkernel
  nkernel = nk
  do i = 1, n
    call softened_pair(r(i), h, phir(i), dphir(i))
  end do
  nkernel = keep
end subroutine sc_softened_pair


!> The gravity of point masses alone (module point_masses) on the loaded particles: pm(11, k)
!> in the dump record's order (m, x, y, z, vx, vy, vz, h, ax, ay, az) replaces the point masses;
!> returns the particles' accelerations and potentials from them, and the point masses'
!> accelerations and potentials (gas and each other).
subroutine sc_point_mass_gravity(n, k, pm, gxo, gyo, gzo, poto, pax, pay, paz, ppot)
  use kinds, only: dp
  use state, only: gx, gy, gz, grpot, set_point_masses, ptm_ax, ptm_ay, ptm_az, ptm_pot
  use point_masses, only: point_mass_gravity
  implicit none
  integer, intent(in) :: n, k
  real(dp), intent(in) :: pm(11, k)
  real(dp), intent(out) :: gxo(n), gyo(n), gzo(n), poto(n), pax(k), pay(k), paz(k), ppot(k)
  !f2py intent(out) gxo, gyo, gzo, poto, pax, pay, paz, ppot
  call set_point_masses(k, pm)
  gx(1:n) = 0; gy(1:n) = 0; gz(1:n) = 0; grpot(1:n) = 0
  call point_mass_gravity()
  gxo = gx(1:n); gyo = gy(1:n); gzo = gz(1:n); poto = grpot(1:n)
  pax = ptm_ax; pay = ptm_ay; paz = ptm_az; ppot = ptm_pot
end subroutine sc_point_mass_gravity
