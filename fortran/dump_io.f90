!> dump_io: the binary dumps restart.sph and outNNN.sph (DUMP, CHECKPT, DUOUT)
!> and the restart read of INIT.
!>
!> Implements spec §10.4 (layout), §10.5 (CHECKPT), §10.6 (DUOUT) and the dump
!> part of §9.13 (INIT restart), with §11 B22 / P1 taken the sane way.
!>
!> Layout (§10.4): Fortran unformatted sequential records framed by 4-byte
!> length markers. Record 1 = header (10 int32 + 27 reals, order below), records
!> 2..N+1 = one particle each (21 reals), last record = (N, NLEFT) as int32.
!> The reals are float32 (REALSIZE = 4: the original's layout, byte-compatible)
!> or float64 (REALSIZE = 8: exact restarts; the integers stay int32, so the
!> header payload is 256 bytes and a particle record 168 bytes). T is written as
!> a real of the same size, so an 8-byte dump keeps the float64 T (§11 P1).
!> We write with access='stream' and explicit markers, so the bytes do not depend
!> on compiler flags; the writer uses native byte order, the reader accepts both.
!>
!> Writes are atomic and durable: the file is written to '.<name>.tmp' in the same
!> folder, flushed, closed, fsync'ed (so its blocks are on disk before its name
!> is), renamed over the target (rename(2) is atomic within a folder) and the
!> folder is fsync'ed (so the new name survives a power cut). A run killed at any
!> moment therefore leaves either the old or the new file, never a half-written
!> one; a write error (disk full, quota, I/O error) gives a one-line message and
!> leaves the old file untouched. The temporary name is fixed (no PID), so a
!> temporary left by a killed run is simply replaced by the next write.
!> Every file written (dumps and restart.aux) gets the SHA-256 checksum file <name>.sha256
!> beside it (module checksum: written around the rename so that it matches the file in
!> place at every moment); read_restart verifies it and refuses a file that does not match
!> (ierr 11); a dump without one (a legacy dump) is accepted and noted in the log.
!>
!> MPI: dump writes from rank 0 only and uses no communication, so it may be called
!> by every rank or by rank 0 alone. checkpt and duout are collective (every rank
!> calls them, as the driver does): rank 0 writes and shares the outcome, and a
!> failed write stops every rank cleanly with one line (parallel.stop_run, exit
!> code 3). read_restart is collective over `comm` (rank 0 reads and broadcasts).
!>
!> The physics record: runs with NINTVAR = 2 or NEOS = 1 (module eos) append one more record
!> after the (N, NLEFT) trailer, so that the N+2 records of §10.4 keep their layout (a legacy
!> reader that reads them stops before it) and runs that use neither write exactly the legacy
!> bytes. Its payload: the 8-byte magic 'SCPHYS01', NEOS and NINTVAR (int32), MUNIT and RUNIT
!> (reals of the dump's size), then for NEOS = 1 the mean molecular weights MOLWEIGHT(N)
!> (reals). With NINTVAR = 2 the particle field A holds u and ADOT du/dt. Runs with point
!> masses (MCO, module point_masses) write 'SCPHYS02' instead: NPTMASS (int32) follows NINTVAR
!> and the reals end with m, x, y, z, vx, vy, vz, h, ax, ay, az of each point mass. read_restart refuses
!> a dump whose NEOS, NINTVAR, MUNIT or RUNIT differ from sph.input's, and turns the A of a
!> dump without the record into u (P = A rho^GAM at the dump's rho; NEOS = 1: mean molecular
!> weight MEANMU) when sph.input asks for NINTVAR = 2, so that an old relaxed star continues
!> with the energy equation.
!> restart.aux (DUMPBYTES = 8 only): the legacy layout has no room for the state of
!> the last iteration that the first TSTEP of a restart needs with artificial viscosity
!> (UIJMAX for NAV = 1, 2; DIVV for NAV = 3, §8.1, not restored by the original, §9.13).
!> CHECKPT writes it next to restart.sph (atomically, after it): 8-byte magic
!> 'SCAUX001', N, NIT (int64), T (float64, bit-identical to the dump's), then UIJMAX(N),
!> DIVV(N) (float64), native byte order. read_restart_aux loads it only when N, NIT
!> and T match the dump just read, so a stale or missing file only costs bit-exactness.
!> Runs with NGRADH = 1 or NAV = 4 write 'SCAUX002' instead: after T come DT (float64, the last
!> step: the variable-step kick of module integrator and gradh's extrapolation of h need it)
!> and FLAGS (int64), then UIJMAX(N), DIVV(N) and the arrays FLAGS names, in this order:
!> 1 = the Cullen-Dehnen ALPHA_i(N) (NAV = 4), 2 = HPREV(N), the h of the solve before the last
!> (NGRADH = 1), 4 = the memory order of the particles (PARTICLEORDER = 1, module
!> particle_order: the user's number of the particle in each slot, N int64), which the resumed
!> run takes over; a run that reordered its particles writes SCAUX002 for it.
!>
!> Timing (module timing): DUMP, CHECKPT and DUOUT are timed as I/O (ph_io), the
!> broadcast of the outcome included.
!>
!> Run-time parameters: DUMPBYTES (params; the REALSIZE of CHECKPT/DUOUT), NITCH.
module dump_io
  use, intrinsic :: iso_fortran_env, only: int8, int64, output_unit
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  use mpi, only: MPI_Bcast, MPI_INTEGER, MPI_DOUBLE_PRECISION, MPI_CHARACTER, MPI_LOGICAL
  use kinds, only: dp, sp, i4
  use params, only: tf, dtout, gam, nnopt, nav, alpha, beta, eta2, ngr, &
       xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, &
       hmin, hmax, nrelax, trelax, sep0, ngravrad, sol, nitch, dumpbytes, ngrav, quiet, ngradh, &
       neos, nintvar, munit, runit, meanmu
  use state, only: npart, nleft, nit, nout, initgr, t, dt, omega2, q2, q3, allocate_state, &
       x, y, z, am, hp, rho, vx, vy, vz, vxdot, vydot, vzdot, a, adot, gx, gy, gz, grpot, &
       ux, uy, uz, uijmax, divv, alphaav, ensure_alphaav, hprev, molweight, ensure_molweight, &
       nptm, ptm_fields, point_mass_record, set_point_masses, clear_point_masses, slot_number, &
       in_user_order, reordered, user_of
  use parallel, only: comm, nprocs, is_root, abort_run, stop_run, mem_available_bytes, &
       run_memory_bytes, format_gbytes, repr_real
  use timing, only: timer_push, timer_pop, ph_io
  use eos, only: energy_from_entropic_a
  use checksum, only: sha256_state, sha256_of, sha256_init, sha256_update, sha256_hex, checksum_prepare, &
       checksum_complete, checksum_verify, fsync_path, rename_path, delete_file, verified, &
       no_checksum
  implicit none
  private

  public :: dump, checkpt, duout, read_restart, read_restart_aux

  !> restart.aux SCAUX002 flags: which optional arrays follow DIVV, in this order
  integer(int64), parameter :: aux_alpha = 1, aux_hprev = 2, aux_order = 4

  !> Values of the last dump read by read_restart that sph.input overrides
  !> (§9.13): the lead may compare them with params and warn.
  real(dp), public, protected :: dump_box(6) = 0   !< XGRMIN,XGRMAX,YGRMIN,YGRMAX,ZGRMIN,ZGRMAX
  integer,  public, protected :: dump_ngravrad = 0 !< NGRAVRAD of the dump (the original used it, B22)
  real(dp), public, protected :: dump_sol = 0      !< SOL of the dump (the original used it, B22)
  !> The whole header of the last dump read, in file order: integers
  !> N,NNOPT,NOUT,NLEFT,NIT,NAV,NGR,NRELAX,INITGR,NGRAVRAD and reals
  !> HMIN,HMAX,GAM,SEP0,TF,DTOUT,T,ALPHA,BETA,ETA2,XGRMIN..ZGRMAX,XGRLIM,YGRLIM,
  !> ZGRLIM,TRELAX,SOL,Q2XX,Q2XY,Q2XZ,Q2YY,Q2YZ,Q2ZZ.
  integer,  public, protected :: dump_hdr_i(10) = 0
  real(dp), public, protected :: dump_hdr_r(27) = 0
  integer,  public, protected :: dump_realsize = 0  !< 4 or 8: REALSIZE of the last dump read
  character(len=8), parameter :: phys_magic = 'SCPHYS01'   !< the physics record (module header)
  character(len=8), parameter :: phys_magic2 = 'SCPHYS02'  !< ... with point masses

  integer, parameter :: nhdr = 37       !< header items
  integer, parameter :: nfield = 21     !< reals per particle record
  character(len=5), parameter :: field_name(nfield) = [character(len=5) :: 'X', 'Y', 'Z', &
       'AM', 'HP', 'RHO', 'VX', 'VY', 'VZ', 'VXDOT', 'VYDOT', 'VZDOT', 'A', 'ADOT', 'GX', 'GY', &
       'GZ', 'GRPOT', 'UX', 'UY', 'UZ']
  !> Header item types in file order (§10.4): 0 = int32, 1 = real.
  integer, parameter :: hdr_is_real(nhdr) = [0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 1, 0, 1, 1, 1, 0, &
       1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 1, 0, 0, 1, 1, 1, 1, 1, 1, 1]


contains

  ! ------------------------------------------------------------------------------------------
  ! Writing
  ! ------------------------------------------------------------------------------------------

  !> DUMP (§10.4): write the state to `filename` with reals of `realsize` bytes (4 or 8).
  !> Only rank 0 writes. Header values come from params and state. Without `ierr` an
  !> error ends the run (abort_run) with a one-line message naming the file; with it,
  !> ierr /= 0 and errmsg are returned. An existing file is replaced only on success.
  subroutine dump(filename, realsize, ierr, errmsg)
    character(len=*), intent(in) :: filename
    integer, intent(in) :: realsize
    integer, intent(out), optional :: ierr
    character(len=*), intent(out), optional :: errmsg
    integer :: ios
    character(len=512) :: msg

    call timer_push(ph_io)
    ios = 0
    msg = ''
    ! Checked on every rank, so that a bad REALSIZE gives the same ierr everywhere.
    if (realsize /= 4 .and. realsize /= 8) then
      ios = 1
      write(msg, '(a,i0)') trim(filename)//': REALSIZE must be 4 or 8, got ', realsize
    else if (is_root()) then
      call write_dump_file(filename, realsize, ios, msg)
    end if
    if (present(ierr)) then
      ierr = ios
      if (present(errmsg)) errmsg = msg
    else if (ios /= 0) then
      call abort_run('DUMP: '//trim(msg), 3)
    end if
    call timer_pop()
  end subroutine dump

  !> CHECKPT (§10.5): every NITCH iterations, overwrite restart.sph (DUMPBYTES reals);
  !> with `force` regardless of NITCH (the CHECKMIN timer, a signal), `reason` is then
  !> added to the message. Collective. The driver calls it at the very end of an
  !> iteration (after OUTPUT and the relaxation-off switch, unlike the original, which
  !> ran it before OUTPUT), so restart.sph holds exactly the state and the NOUT the next
  !> iteration starts from and a restart reproduces the outNNN.sph files (§11 B23).
  subroutine checkpt(force, reason)
    logical, intent(in), optional :: force
    character(len=*), intent(in), optional :: reason
    logical :: now
    now = .false.
    if (present(force)) now = force
    if (.not. now) then
      if (nitch <= 0) return
      if (mod(nit, nitch) /= 0) return
    end if
    call timer_push(ph_io)
    if (is_root()) then
      if (present(reason)) then
        write(output_unit, *) 'CHECKPT: writing local checkpt file at NIT=', nit, ' (', &
             reason, ')'
      else
        write(output_unit, *) 'CHECKPT: writing local checkpt file at NIT=', nit
      end if
      flush(output_unit)
    end if
    call collective_dump('restart.sph', dumpbytes)
    if (dumpbytes == 8 .and. is_root()) call write_restart_aux('restart.aux')
    call timer_pop()
  end subroutine checkpt

  !> restart.aux for the restart.sph just written (see the module header). A failure
  !> is only reported: restart.sph is complete, a restart from it is merely not bit-exact.
  subroutine write_restart_aux(filename)
    character(len=*), intent(in) :: filename
    character(len=:), allocatable :: tmpname
    integer(int8), allocatable :: buf(:)
    integer :: unit, ios, ios2
    integer(int8) :: mold(1)
    character(len=256) :: iom
    character(len=512) :: cmsg
    character(len=64) :: digest
    logical :: wrote_final
    integer(int64) :: flags
    tmpname = '.'//filename//'.tmp'
    iom = ''
    if (nav == 4 .or. ngradh == 1 .or. reordered) then
      flags = 0
      if (nav == 4) flags = flags + aux_alpha
      if (ngradh == 1) flags = flags + aux_hprev
      if (reordered) flags = flags + aux_order
      buf = [transfer('SCAUX002', mold), transfer(int(npart, int64), mold), &
           transfer(int(nit, int64), mold), transfer(t, mold), transfer(dt, mold), &
           transfer(flags, mold), transfer(in_user_order(uijmax, npart), mold), &
           transfer(in_user_order(divv, npart), mold)]
      if (nav == 4) buf = [buf, transfer(in_user_order(alphaav, npart), mold)]
      if (ngradh == 1) buf = [buf, transfer(in_user_order(hprev, npart), mold)]
      if (reordered) buf = [buf, transfer(int(user_of(1:npart), int64), mold)]
    else
      buf = [transfer('SCAUX001', mold), transfer(int(npart, int64), mold), &
           transfer(int(nit, int64), mold), transfer(t, mold), &
           transfer(in_user_order(uijmax, npart), mold), transfer(in_user_order(divv, npart), mold)]
    end if
    digest = sha256_of(buf)
    open(newunit=unit, file=tmpname, access='stream', form='unformatted', status='replace', &
         action='write', iostat=ios, iomsg=iom)
    if (ios == 0) then
      write(unit, iostat=ios, iomsg=iom) buf
      close(unit, iostat=ios2)
      if (ios == 0) ios = ios2
    end if
    if (ios == 0) then
      if (.not. fsync_path(tmpname)) ios = 1
    end if
    if (ios == 0) then
      call checksum_prepare(filename, digest, wrote_final, ios, cmsg)
      if (ios /= 0) iom = cmsg(1:len(iom))
    end if
    if (ios == 0) then
      if (.not. rename_path(tmpname, filename)) ios = 1
    end if
    if (ios /= 0) then
      call delete_file(tmpname)
      write(output_unit, '(a)') ' CHECKPT: warning: '//filename//' not written: '//trim(iom)
      return
    end if
    call checksum_complete(filename, digest, wrote_final)
  end subroutine write_restart_aux

  !> After read_restart: load UIJMAX and DIVV from `filename` if it belongs to the dump
  !> just read (same N, NIT and T); found = .false. otherwise (missing, stale, other
  !> byte order). Collective over `comm` when nprocs > 1.
  subroutine read_restart_aux(filename, found, order)
    character(len=*), intent(in) :: filename
    logical, intent(out) :: found
    !> the memory order of the run that wrote it (slot -> user; module particle_order), if kept
    integer, allocatable, intent(out) :: order(:)
    character(len=8) :: magic
    character(len=512) :: cmsg
    integer(int64) :: n8, nit8, fsize
    integer(int8), allocatable :: buf(:)
    real(dp) :: t8
    integer :: unit, ios, mpierr, status, k0, nextra
    integer(int64) :: flags
    logical :: exists, has_order
    found = .false.
    if (is_root()) then
      inquire(file=filename, exist=exists)
      if (exists) then
        open(newunit=unit, file=filename, access='stream', form='unformatted', status='old', &
             action='read', iostat=ios)
        if (ios == 0) then
          inquire(unit=unit, size=fsize)
          if (fsize >= 32 + 16 * int(npart, int64)) then
            allocate(buf(fsize))
            read(unit, iostat=ios) buf
            if (ios == 0) then
              ! a damaged restart.aux is not used (restart.sph alone is a valid restart)
              call checksum_verify(filename, sha256_of(buf), status, cmsg)
              if (status == verified .or. status == no_checksum) then
                magic = transfer(buf(1:8), magic)
                n8 = transfer(buf(9:16), n8)
                nit8 = transfer(buf(17:24), nit8)
                t8 = transfer(buf(25:32), t8)
                ! SCAUX002: DT and the flags of the optional arrays after T
                k0 = 32
                flags = 0
                nextra = 0
                if (magic == 'SCAUX002' .and. fsize >= 48) then
                  k0 = 48
                  flags = transfer(buf(41:48), flags)
                  if (iand(flags, aux_alpha) /= 0) nextra = nextra + 1
                  if (iand(flags, aux_hprev) /= 0) nextra = nextra + 1
                  if (iand(flags, aux_order) /= 0) nextra = nextra + 1
                end if
                if ((magic == 'SCAUX001' .or. magic == 'SCAUX002') .and. &
                     fsize == k0 + 8 * (2 + nextra) * int(npart, int64) .and. n8 == npart .and. &
                     nit8 == nit .and. t8 == t .and. (nav /= 4 .or. iand(flags, aux_alpha) /= 0) &
                     .and. (ngradh /= 1 .or. iand(flags, aux_hprev) /= 0)) then
                  if (k0 == 48) dt = transfer(buf(33:40), 0.0_dp)
                  uijmax(1:npart) = transfer(buf(k0+1:k0+8*npart), 0.0_dp, npart)
                  divv(1:npart) = transfer(buf(k0+1+8*npart:k0+16*npart), 0.0_dp, npart)
                  k0 = k0 + 16 * npart
                  if (iand(flags, aux_alpha) /= 0) then
                    call ensure_alphaav(alpha)
                    alphaav(1:npart) = transfer(buf(k0+1:k0+8*npart), 0.0_dp, npart)
                    k0 = k0 + 8 * npart
                  end if
                  if (iand(flags, aux_hprev) /= 0) then
                    if (allocated(hprev)) deallocate(hprev)
                    allocate(hprev(npart))
                    hprev(1:npart) = transfer(buf(k0+1:k0+8*npart), 0.0_dp, npart)
                    k0 = k0 + 8 * npart
                  end if
                  if (iand(flags, aux_order) /= 0) &
                       order = int(transfer(buf(k0+1:k0+8*npart), 0_int64, npart))
                  found = .true.
                end if
              else if (.not. quiet) then
                write(output_unit, '(a)') ' INIT: '//trim(cmsg)//': not used'
              end if
            end if
          end if
          close(unit)
        end if
      end if
      if (.not. found) then
        uijmax(1:npart) = 0
        divv(1:npart) = 0
      end if
    end if
    if (nprocs > 1) then
      call MPI_Bcast(found, 1, MPI_LOGICAL, 0, comm, mpierr)
      if (found) then
        call MPI_Bcast(dt, 1, MPI_DOUBLE_PRECISION, 0, comm, mpierr)
        if (nav == 4) then
          call ensure_alphaav(alpha)
          call MPI_Bcast(alphaav, npart, MPI_DOUBLE_PRECISION, 0, comm, mpierr)
        end if
        if (ngradh == 1) then
          if (.not. allocated(hprev)) allocate(hprev(npart))
          call MPI_Bcast(hprev, npart, MPI_DOUBLE_PRECISION, 0, comm, mpierr)
        end if
        call MPI_Bcast(uijmax, npart, MPI_DOUBLE_PRECISION, 0, comm, mpierr)
        call MPI_Bcast(divv, npart, MPI_DOUBLE_PRECISION, 0, comm, mpierr)
        has_order = allocated(order)
        call MPI_Bcast(has_order, 1, MPI_LOGICAL, 0, comm, mpierr)
        if (has_order) then
          if (.not. allocated(order)) allocate(order(npart))
          call MPI_Bcast(order, npart, MPI_INTEGER, 0, comm, mpierr)
        end if
      end if
    end if
  end subroutine read_restart_aux

  !> dump() from every rank: rank 0 writes, every rank learns the outcome, and a
  !> failure stops the run (exit code 3) with one line naming the file.
  subroutine collective_dump(filename, realsize)
    character(len=*), intent(in) :: filename
    integer, intent(in) :: realsize
    integer :: ios, mpierr
    character(len=512) :: msg
    call dump(filename, realsize, ios, msg)
    if (nprocs > 1) then
      call MPI_Bcast(ios, 1, MPI_INTEGER, 0, comm, mpierr)
      call MPI_Bcast(msg, len(msg), MPI_CHARACTER, 0, comm, mpierr)
    end if
    if (ios /= 0) call stop_run('DUMP: '//trim(msg), 3)
  end subroutine collective_dump

  !> DUOUT (§10.6): write outNNN.sph for the current NOUT (the caller increments NOUT).
  !> Collective (see the module header).
  !> Deviation from StarCrash 1.0: for NOUT > 999 the number is written with as many
  !> digits as it needs (out1000.sph) instead of the original's asterisks (out***.sph).
  subroutine duout()
    character(len=15) :: fname   ! 15 characters, as the original's message layout
    call timer_push(ph_io)
    if (nout >= 0 .and. nout <= 999) then
      write(fname, '(a,i3.3,a)') 'out', nout, '.sph'
    else
      write(fname, '(a,i0,a)') 'out', nout, '.sph'
    end if
    if (is_root() .and. .not. quiet) then
      ! The original prints T as a default (4-byte) REAL list-directed; keep that look.
      write(output_unit, *) 'DUOUT: writing file ', fname, ' at t=', real(t, sp)
      flush(output_unit)
    end if
    call collective_dump(trim(fname), dumpbytes)
    call timer_pop()
  end subroutine duout

  !> Write the file through a temporary, fsync it and rename it over `filename`
  !> (realsize 4 or 8); then fsync the folder so the rename is durable.
  subroutine write_dump_file(filename, realsize, ios, msg)
    character(len=*), intent(in) :: filename
    integer, intent(in) :: realsize
    integer, intent(out) :: ios
    character(len=*), intent(out) :: msg
    character(len=:), allocatable :: tmpname
    integer(int8), allocatable :: hbuf(:), pbuf(:), tbuf(:)
    integer :: unit, ios2, islash
    integer(int8) :: mold(1)
    character(len=256) :: iom
    character(len=64) :: digest
    type(sha256_state) :: sha
    logical :: synced, wrote_final

    ios = 0
    msg = ''
    if (.not. allocated(x)) then
      ios = 1
      msg = trim(filename)//': no particle state to dump'
      return
    end if

    call build_header(realsize, hbuf)
    call build_particles(realsize, pbuf)
    tbuf = transfer([int(8, i4), int(npart, i4), int(nleft, i4), int(8, i4)], mold)
    if (nintvar == 2 .or. neos == 1 .or. nptm > 0) call append_physics_record(realsize, tbuf)
    ! the checksum of the bytes written (module checksum), beside the file
    call sha256_init(sha)
    call sha256_update(sha, hbuf)
    call sha256_update(sha, pbuf)
    call sha256_update(sha, tbuf)
    digest = sha256_hex(sha)

    ! Temporary name '.<name>.tmp' in the target's folder, so rename(2) is atomic.
    islash = index(filename, '/', back=.true.)
    tmpname = filename(1:islash)//'.'//filename(islash+1:)//'.tmp'

    open(newunit=unit, file=tmpname, access='stream', form='unformatted', status='replace', &
         action='write', iostat=ios, iomsg=iom)
    if (ios /= 0) then
      msg = trim(filename)//': cannot create temporary file '//tmpname//': '//trim(iom)
      return
    end if
    write(unit, iostat=ios, iomsg=iom) hbuf, pbuf, tbuf
    if (ios == 0) flush(unit, iostat=ios, iomsg=iom)
    if (ios /= 0) then
      msg = trim(filename)//': write failed (target left unchanged): '//trim(iom)
      close(unit, status='delete', iostat=ios2)
      return
    end if
    close(unit, status='keep', iostat=ios, iomsg=iom)
    if (ios /= 0) then
      msg = trim(filename)//': closing the temporary file failed (target left unchanged): ' &
           //trim(iom)
      call delete_file(tmpname)
      return
    end if
    ! The data must be on disk before the new name is, or a power cut could leave
    ! a complete-looking name with missing blocks.
    if (.not. fsync_path(tmpname)) then
      ios = 2
      msg = trim(filename)//': fsync of the temporary file '//tmpname// &
           ' failed (target left unchanged)'
      call delete_file(tmpname)
      return
    end if
    ! <name>.sha256 lists the digest of whichever version is in place at every moment
    call checksum_prepare(filename, digest, wrote_final, ios, msg)
    if (ios /= 0) then
      ios = 2
      msg = trim(msg)//' (target left unchanged)'
      call delete_file(tmpname)
      return
    end if
    if (.not. rename_path(tmpname, filename)) then
      ios = 2
      msg = trim(filename)//': cannot rename '//tmpname//' over it (target left unchanged)'
      call delete_file(tmpname)
      return
    end if
    ! Make the rename durable; a folder that cannot be opened (no read permission)
    ! does not make the dump fail, the file itself is complete.
    if (islash > 0) then
      synced = fsync_path(filename(1:islash))
    else
      synced = fsync_path('.')
    end if
    call checksum_complete(filename, digest, wrote_final)
  end subroutine write_dump_file

  !> Header record, markers included, as bytes in native order.
  subroutine build_header(realsize, buf)
    integer, intent(in) :: realsize
    integer(int8), allocatable, intent(out) :: buf(:)
    integer(i4) :: hi(10)
    real(dp) :: hr(27)
    integer :: k, ki, kr, o, plen
    integer(int8) :: mold(1)

    hi = [int(npart, i4), int(nnopt, i4), int(nout, i4), int(nleft, i4), int(nit, i4), &
         int(nav, i4), int(ngr, i4), int(nrelax, i4), int(initgr, i4), int(ngravrad, i4)]
    hr = [hmin, hmax, gam, sep0, tf, dtout, t, alpha, beta, eta2, &
         xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, &
         trelax, sol, q2(1), q2(2), q2(3), q2(4), q2(5), q2(6)]
    plen = 10 * 4 + 27 * realsize
    allocate(buf(plen + 8))
    buf(1:4) = transfer(int(plen, i4), mold, 4)
    o = 4
    ki = 0
    kr = 0
    do k = 1, nhdr
      if (hdr_is_real(k) == 0) then
        ki = ki + 1
        buf(o+1:o+4) = transfer(hi(ki), mold, 4)
        o = o + 4
      else
        kr = kr + 1
        if (realsize == 4) then
          buf(o+1:o+4) = transfer(real(hr(kr), sp), mold, 4)
        else
          buf(o+1:o+8) = transfer(hr(kr), mold, 8)
        end if
        o = o + realsize
      end if
    end do
    buf(o+1:o+4) = transfer(int(plen, i4), mold, 4)
  end subroutine build_header

  !> Particle records 2..N+1 (markers included) in one buffer, so that they are
  !> written with a single statement.
  subroutine build_particles(realsize, buf)
    integer, intent(in) :: realsize
    integer(int8), allocatable, intent(out) :: buf(:)
    integer :: i, k, plen, rlen
    integer(int64) :: o
    integer(int8) :: mold(1), mk(4)
    real(dp) :: rec(nfield)

    plen = nfield * realsize
    rlen = plen + 8
    allocate(buf(int(rlen, int64) * npart))
    mk = transfer(int(plen, i4), mold, 4)
    ! record k is the particle the user numbers k (module particle_order)
    do k = 1, npart
      i = slot_number(k)
      o = int(k - 1, int64) * rlen
      rec = [x(i), y(i), z(i), am(i), hp(i), rho(i), vx(i), vy(i), vz(i), &
           vxdot(i), vydot(i), vzdot(i), a(i), adot(i), gx(i), gy(i), gz(i), grpot(i), &
           ux(i), uy(i), uz(i)]
      buf(o+1:o+4) = mk
      if (realsize == 4) then
        buf(o+5:o+4+plen) = transfer(real(rec, sp), mold, plen)
      else
        buf(o+5:o+4+plen) = transfer(rec, mold, plen)
      end if
      buf(o+5+plen:o+8+plen) = mk
    end do
  end subroutine build_particles

  !> The physics record (module header), markers included, appended to buf.
  subroutine append_physics_record(realsize, buf)
    integer, intent(in) :: realsize
    integer(int8), allocatable, intent(inout) :: buf(:)
    integer(int8), allocatable :: rec(:)
    real(dp), allocatable :: vals(:)
    integer(int8) :: mold(1)
    integer :: plen, nv, nint, o
    nv = 2
    if (neos == 1) nv = nv + npart
    nv = nv + ptm_fields * nptm
    allocate(vals(nv))
    vals(1:2) = [munit, runit]
    o = 2
    if (neos == 1) then
      vals(3:2+npart) = in_user_order(molweight, npart)
      o = 2 + npart
    end if
    if (nptm > 0) vals(o+1:nv) = reshape(point_mass_record(), [ptm_fields * nptm])
    nint = 2
    if (nptm > 0) nint = 3   ! SCPHYS02: NPTMASS after NINTVAR
    plen = 8 + 4 * nint + nv * realsize
    allocate(rec(plen + 8))
    rec(1:4) = transfer(int(plen, i4), mold, 4)
    if (nptm > 0) then
      rec(5:12) = transfer(phys_magic2, mold, 8)
      rec(13:24) = transfer([int(neos, i4), int(nintvar, i4), int(nptm, i4)], mold, 12)
    else
      rec(5:12) = transfer(phys_magic, mold, 8)
      rec(13:20) = transfer([int(neos, i4), int(nintvar, i4)], mold, 8)
    end if
    o = 12 + 4 * nint
    if (realsize == 4) then
      rec(o+1:o+nv*4) = transfer(real(vals, sp), mold, nv * 4)
    else
      rec(o+1:o+nv*8) = transfer(vals, mold, nv * 8)
    end if
    rec(plen+5:plen+8) = transfer(int(plen, i4), mold, 4)
    buf = [buf, rec]
  end subroutine append_physics_record

  ! ------------------------------------------------------------------------------------------
  ! Reading
  ! ------------------------------------------------------------------------------------------

  !> Restart read of INIT (§9.13): read `filename` (4- or 8-byte reals, either byte
  !> order), validate it, allocate the state and fill it. Taken from the dump: N, NOUT,
  !> NLEFT, NIT, T, INITGR, Q2 and the 21 particle fields. Not taken (sph.input wins):
  !> NNOPT, HMIN, HMAX, GAM, SEP0, TF, DTOUT, NAV, ALPHA, BETA, ETA2, NGR, the box and
  !> limits, NRELAX, TRELAX, and -- unlike the original (B22) -- NGRAVRAD and SOL; those
  !> stay available in dump_hdr_i/dump_hdr_r, dump_box, dump_ngravrad and dump_sol.
  !> DT, OMEGA2 and Q3 are set to 0; arrays not in the dump are 0 (allocate_state).
  !> Refused, with a one-line message: every layout problem (the messages share their
  !> wording with starcrash.io.read_dump), a particle count whose state cannot fit in
  !> MemAvailable (parallel.run_memory_bytes), NNOPT >= N, and a NaN/Inf in T or in any
  !> particle field (e.g. a crash_NNNNNN.sph renamed restart.sph), and a file that does not
  !> match its checksum file <name>.sha256 (module checksum; none: noted in the log).
  !> Collective over `comm` when nprocs > 1: rank 0 reads and broadcasts; every rank
  !> returns the same ierr (0 = success) and errmsg (one line naming the file).
  subroutine read_restart(filename, ierr, errmsg)
    character(len=*), intent(in) :: filename
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    character(len=512) :: msg
    real(dp), allocatable :: pdata(:,:), molw(:), ptm(:,:)
    integer :: hi(10), rs, mpierr, checked, phys_i(4)
    real(dp) :: hr(27), phys_r(2)

    ierr = 0
    msg = ''
    hi = 0
    hr = 0
    rs = 0
    phys_i = 0
    phys_r = 0
    if (is_root()) then
      call read_dump_file(filename, hi, hr, rs, pdata, ierr, msg, checked, phys_i, phys_r, molw, &
           ptm)
      if (ierr == 0) call check_physics(filename, rs, phys_i, phys_r, ierr, msg)
      if (ierr == 0 .and. checked == no_checksum .and. .not. quiet) write(output_unit, '(a)') &
           ' INIT: '//filename//': no checksum file '//filename//'.sha256 (a legacy dump): '// &
           'not verified'
    end if
    if (nprocs > 1) then
      call MPI_Bcast(ierr, 1, MPI_INTEGER, 0, comm, mpierr)
      call MPI_Bcast(msg, len(msg), MPI_CHARACTER, 0, comm, mpierr)
    end if
    errmsg = msg
    if (ierr /= 0) return
    if (nprocs > 1) then
      call MPI_Bcast(hi, 10, MPI_INTEGER, 0, comm, mpierr)
      call MPI_Bcast(hr, 27, MPI_DOUBLE_PRECISION, 0, comm, mpierr)
      call MPI_Bcast(rs, 1, MPI_INTEGER, 0, comm, mpierr)
      if (.not. is_root()) allocate(pdata(hi(1), nfield))
      call MPI_Bcast(pdata, size(pdata), MPI_DOUBLE_PRECISION, 0, comm, mpierr)
      call MPI_Bcast(phys_i, 4, MPI_INTEGER, 0, comm, mpierr)
      if (phys_i(2) == 1) then
        if (.not. is_root()) allocate(molw(hi(1)))
        call MPI_Bcast(molw, hi(1), MPI_DOUBLE_PRECISION, 0, comm, mpierr)
      end if
      if (.not. is_root()) allocate(ptm(ptm_fields, phys_i(4)))
      if (phys_i(4) > 0) call MPI_Bcast(ptm, size(ptm), MPI_DOUBLE_PRECISION, 0, comm, mpierr)
    end if

    dump_hdr_i = hi
    dump_hdr_r = hr
    dump_realsize = rs
    dump_box = hr(11:16)
    dump_ngravrad = hi(10)
    dump_sol = hr(21)

    call allocate_state(hi(1))
    nout = hi(3)
    nleft = hi(4)
    nit = hi(5)
    initgr = hi(9)
    t = hr(7)
    q2 = hr(22:27)
    dt = 0
    omega2 = 0
    q3 = 0
    x = pdata(:, 1);      y = pdata(:, 2);      z = pdata(:, 3)
    am = pdata(:, 4);     hp = pdata(:, 5);     rho = pdata(:, 6)
    vx = pdata(:, 7);     vy = pdata(:, 8);     vz = pdata(:, 9)
    vxdot = pdata(:, 10); vydot = pdata(:, 11); vzdot = pdata(:, 12)
    a = pdata(:, 13);     adot = pdata(:, 14)
    gx = pdata(:, 15);    gy = pdata(:, 16);    gz = pdata(:, 17)
    grpot = pdata(:, 18)
    ux = pdata(:, 19);    uy = pdata(:, 20);    uz = pdata(:, 21)
    if (neos == 1) then
      call ensure_molweight(meanmu)
      if (phys_i(2) == 1) molweight = molw
    end if
    call clear_point_masses()
    if (phys_i(4) > 0) call set_point_masses(phys_i(4), ptm)
    if (nintvar == 2 .and. phys_i(1) == 0) then
      ! a dump of A (no physics record): u at the same pressure and the dump's density
      call energy_from_entropic_a(npart, rho, a, ierr, molweight)
      if (ierr /= 0) then
        write(msg, '(a,i0,a)') trim(filename)//': particle ', ierr, ': its A and RHO give no '// &
             'gas + radiation state (NEOS=1)'
        errmsg = msg
        ierr = 12
        return
      end if
      adot = 0
      if (is_root() .and. .not. quiet) write(output_unit, '(a)') ' INIT: '//trim(filename)// &
           ': A of the dump turned into u (NINTVAR=2) at the same pressure'
    end if

  end subroutine read_restart

  !> A dump's physics record against sph.input (module header); ierr 12 and one line if they
  !> disagree.
  subroutine check_physics(filename, rs, phys_i, phys_r, ierr, msg)
    use text_case, only: istr
    character(len=*), intent(in) :: filename
    integer, intent(in) :: rs, phys_i(4)
    real(dp), intent(in) :: phys_r(2)
    integer, intent(inout) :: ierr
    character(len=*), intent(inout) :: msg
    if (phys_i(1) == 0) return   ! a dump of A: read_restart turns it into u if asked
    if (phys_i(2) /= neos .or. phys_i(3) /= nintvar) then
      ierr = 12
      msg = trim(filename)//' was written with NEOS='//istr(phys_i(2))//', NINTVAR='// &
           istr(phys_i(3))//'; sph.input has NEOS='//istr(neos)//', NINTVAR='//istr(nintvar)// &
           ': they must agree'
    else if (neos == 1 .and. (phys_r(1) /= as_stored(munit) .or. &
         phys_r(2) /= as_stored(runit))) then
      ierr = 12
      msg = trim(filename)//' was written with MUNIT='//repr_real(phys_r(1))//', RUNIT='// &
           repr_real(phys_r(2))//'; sph.input has MUNIT='//repr_real(munit)//', RUNIT='// &
           repr_real(runit)//': they must agree for NEOS=1'
    end if
  contains
    !> v as a dump of REALSIZE rs stores it
    real(dp) function as_stored(v)
      real(dp), intent(in) :: v
      as_stored = v
      if (rs == 4) as_stored = real(real(v, sp), dp)
    end function as_stored
  end subroutine check_physics

  !> Read and validate a dump; pdata(N, 21) in the order of §10.4.
  !> The physics record (module header) gives phys_i = [1, NEOS, NINTVAR, NPTMASS], phys_r =
  !> [MUNIT, RUNIT], for NEOS = 1 molw(N) and the point masses ptm(ptm_fields, NPTMASS);
  !> phys_i(1) = 0 when the dump has none.
  subroutine read_dump_file(filename, hi, hr, rs, pdata, ierr, msg, checked, phys_i, phys_r, &
       molw, ptm)
    character(len=*), intent(in) :: filename
    integer, intent(out) :: hi(10), rs
    real(dp), intent(out) :: hr(27)
    real(dp), allocatable, intent(out) :: pdata(:,:)
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    integer, intent(out) :: checked   !< checksum_verify's status (verified, no_checksum)
    integer, intent(out) :: phys_i(4)
    real(dp), intent(out) :: phys_r(2)
    real(dp), allocatable, intent(out) :: molw(:), ptm(:,:)
    integer(int64) :: fsize, expected, o, body, avail, need, extra
    integer(int8), allocatable :: hbuf(:), buf(:)
    integer(int8) :: b4(4)
    integer :: unit, ios, m, plen, rlen, n, i, k, ki, kr, hoff
    logical :: swap
    character(len=256) :: iom
    character(len=512) :: cmsg
    type(sha256_state) :: sha

    ierr = 0
    msg = ''
    hi = 0
    hr = 0
    rs = 0
    phys_i = 0
    phys_r = 0
    checked = no_checksum
    open(newunit=unit, file=filename, access='stream', form='unformatted', status='old', &
         action='read', iostat=ios, iomsg=iom)
    if (ios /= 0) then
      call fail(1, trim(filename)//': cannot open: '//trim(iom))
      return
    end if
    inquire(unit=unit, size=fsize)

    if (fsize < 4) then
      write(iom, '(a,i0,a)') ': not a StarCrash dump (file has only ', fsize, ' bytes)'
      call fail(2, trim(filename)//trim(iom))
      close(unit)
      return
    end if
    read(unit, pos=1, iostat=ios, iomsg=iom) b4
    if (ios /= 0) then
      call fail(3, trim(filename)//': read error: '//trim(iom))
      close(unit)
      return
    end if
    ! The first marker gives the real size and the byte order: 148 (4-byte reals) or
    ! 256 (8-byte reals), possibly byte-swapped.
    swap = .false.
    m = transfer(b4, 0_i4)
    if (m /= 148 .and. m /= 256) then
      m = transfer(b4(4:1:-1), 0_i4)
      swap = .true.
    end if
    if (m == 148) then
      rs = 4
    else if (m == 256) then
      rs = 8
    else
      write(iom, '(a,i0,a)') ': not a StarCrash dump (first record length ', &
           transfer(b4, 0_i4), ', expected 148 or 256)'
      call fail(2, trim(filename)//trim(iom))
      close(unit)
      return
    end if

    if (fsize < m + 8) then
      write(iom, '(a,i0,a,i0)') ': truncated: header record needs ', m + 8, ' bytes, found ', &
           fsize
      call fail(4, trim(filename)//trim(iom))
      close(unit)
      return
    end if
    allocate(hbuf(m + 4))
    read(unit, pos=5, iostat=ios, iomsg=iom) hbuf
    if (ios /= 0) then
      call fail(3, trim(filename)//': read error in the header: '//trim(iom))
      close(unit)
      return
    end if
    if (marker(hbuf(m+1:m+4), swap) /= m) then
      write(iom, '(a,i0,a,i0,a)') ': record 1: bad record marker (closing marker ', &
           marker(hbuf(m+1:m+4), swap), ', expected ', m, ')'
      call fail(5, trim(filename)//trim(iom))
      close(unit)
      return
    end if
    ki = 0
    kr = 0
    hoff = 0
    do k = 1, nhdr
      if (hdr_is_real(k) == 0) then
        ki = ki + 1
        hi(ki) = marker(hbuf(hoff+1:hoff+4), swap)
        hoff = hoff + 4
      else
        kr = kr + 1
        hr(kr) = real_at(hbuf(hoff+1:hoff+rs), rs, swap)
        hoff = hoff + rs
      end if
    end do

    n = hi(1)
    if (n < 1) then
      write(iom, '(a,i0,a)') ': header N=', n, ' must be >= 1'
      call fail(6, trim(filename)//trim(iom))
      close(unit)
      return
    end if
    if (hi(4) < 1 .or. hi(4) > n) then
      write(iom, '(a,i0,a,i0)') ': header NLEFT=', hi(4), ' outside 1..N=', n
      call fail(6, trim(filename)//trim(iom))
      close(unit)
      return
    end if
    plen = nfield * rs
    rlen = plen + 8
    body = int(rlen, int64) * n + 16
    expected = m + 8 + body
    extra = 0
    ! more bytes than the N+2 records: the physics record, if it parses (below)
    if (fsize > expected .and. fsize - expected >= 24 + 2 * rs) extra = fsize - expected
    if (fsize /= expected + extra) then
      if (fsize < expected) then
        write(iom, '(a,i0,a,i0,a,i0)') ': truncated: expected ', expected, ' bytes for N=', n, &
             ', found ', fsize
      else
        write(iom, '(a,i0,a,i0,a,i0)') ': trailing data: expected ', expected, ' bytes for N=', n, &
             ', found ', fsize
      end if
      call fail(4, trim(filename)//trim(iom))
      close(unit)
      return
    end if
    ! Every rank will hold all N particles: refuse a dump that cannot fit (§1.5).
    avail = mem_available_bytes()
    need = run_memory_bytes(int(n, int64), nnopt, ngrav, ngr > 0)
    if (avail > 0 .and. need > avail) then
      write(iom, '(a,i0,a,a,a,a,a)') ': header N=', n, ' needs at least ', format_gbytes(need), &
           ' of memory per MPI rank, only ', format_gbytes(avail), &
           ' is available (MemAvailable)'
      call fail(8, trim(filename)//trim(iom))
      close(unit)
      return
    end if

    allocate(buf(body + extra))
    read(unit, pos=m + 9, iostat=ios, iomsg=iom) buf
    close(unit)
    if (ios /= 0) then
      call fail(3, trim(filename)//': read error in the particle records: '//trim(iom))
      return
    end if
    ! the checksum file beside it (module checksum), before the records are interpreted
    call sha256_init(sha)
    call sha256_update(sha, b4)
    call sha256_update(sha, hbuf)
    call sha256_update(sha, buf)
    call checksum_verify(filename, sha256_hex(sha), checked, cmsg)
    if (checked /= verified .and. checked /= no_checksum) then
      call fail(11, trim(cmsg))
      return
    end if

    allocate(pdata(n, nfield))
    do i = 1, n
      o = int(i - 1, int64) * rlen
      if (marker(buf(o+1:o+4), swap) /= plen .or. marker(buf(o+5+plen:o+8+plen), swap) /= plen) &
           then
        write(iom, '(a,i0,a,i0,a)') ': record ', i + 1, ': bad record marker (particle ', i, ')'
        call fail(5, trim(filename)//trim(iom))
        deallocate(pdata)
        return
      end if
      if (swap) then
        do k = 1, nfield
          buf(o+5+(k-1)*rs:o+4+k*rs) = buf(o+4+k*rs:o+5+(k-1)*rs:-1)
        end do
      end if
      if (rs == 4) then
        pdata(i, :) = real(transfer(buf(o+5:o+4+plen), 0.0_sp, nfield), dp)
      else
        pdata(i, :) = transfer(buf(o+5:o+4+plen), 0.0_dp, nfield)
      end if
    end do
    o = int(n, int64) * rlen
    if (marker(buf(o+1:o+4), swap) /= 8 .or. marker(buf(o+13:o+16), swap) /= 8) then
      write(iom, '(a,i0,a)') ': record ', n + 2, ': bad record marker (the (N, NLEFT) trailer)'
      call fail(5, trim(filename)//trim(iom))
      deallocate(pdata)
      return
    end if
    k = marker(buf(o+5:o+8), swap)
    if (k /= n) then
      write(iom, '(a,i0,a,i0)') ': trailer N=', k, ' disagrees with header N=', n
      call fail(7, trim(filename)//trim(iom))
      deallocate(pdata)
      return
    end if
    k = marker(buf(o+9:o+12), swap)
    if (k /= hi(4)) then
      write(iom, '(a,i0,a,i0)') ': trailer NLEFT=', k, ' disagrees with header NLEFT=', hi(4)
      call fail(7, trim(filename)//trim(iom))
      deallocate(pdata)
      return
    end if
    if (extra > 0) then
      call parse_physics_record(buf(body+1:body+extra))
      if (ierr /= 0) then
        deallocate(pdata)
        return
      end if
    end if
    ! ADJUST could never reach NNOPT neighbours (the rule of the Python driver, too)
    if (nnopt >= n) then
      write(iom, '(a,i0,a,i0,a)') 'sph.input: NNOPT=', nnopt, ' must be below the N=', n, &
           ' particles of '//trim(filename)
      call fail(10, trim(iom))
      deallocate(pdata)
      return
    end if
    ! A NaN or Inf cannot be continued (a crash_NNNNNN.sph renamed restart.sph, a bit flip):
    ! refuse it here with the particle and the field rather than crash in NENE.
    if (.not. ieee_is_finite(hr(7))) then
      call fail(9, trim(filename)//': header T='//repr_real(hr(7))//' is not finite')
      deallocate(pdata)
      return
    end if
    if (.not. all(ieee_is_finite(pdata))) then
      do i = 1, n
        do k = 1, nfield
          if (.not. ieee_is_finite(pdata(i, k))) then
            write(iom, '(a,i0,a)') ': particle ', i, ': '//trim(field_name(k))//'='// &
                 repr_real(pdata(i, k))//' is not finite'
            call fail(9, trim(filename)//trim(iom))
            deallocate(pdata)
            return
          end if
        end do
      end do
    end if

  contains

    subroutine fail(code, text)
      integer, intent(in) :: code
      character(len=*), intent(in) :: text
      ierr = code
      msg = text
    end subroutine fail

    !> The record after the trailer: the physics record or, if it is not one, trailing data.
    subroutine parse_physics_record(eb)
      integer(int8), intent(inout) :: eb(:)
      integer :: elen, nv, kv, nint, o0, nexpect, c
      character(len=8) :: magic
      elen = marker(eb(1:4), swap)
      magic = transfer(eb(5:12), phys_magic)
      if (elen + 8 /= size(eb) .or. (magic /= phys_magic .and. magic /= phys_magic2)) then
        write(iom, '(a,i0,a,i0,a,i0)') ': trailing data: expected ', expected, ' bytes for N=', &
             n, ', found ', fsize
        call fail(4, trim(filename)//trim(iom))
        return
      end if
      if (marker(eb(elen+5:elen+8), swap) /= elen) then
        write(iom, '(a,i0,a)') ': record ', n + 3, ': bad record marker (the physics record)'
        call fail(5, trim(filename)//trim(iom))
        return
      end if
      nint = 2
      if (magic == phys_magic2) nint = 3
      phys_i = [1, marker(eb(13:16), swap), marker(eb(17:20), swap), 0]
      if (nint == 3) phys_i(4) = marker(eb(21:24), swap)
      o0 = 12 + 4 * nint                 ! the bytes before the first real
      nv = (elen - o0 + 4) / rs
      nexpect = 2 + merge(n, 0, phys_i(2) == 1) + ptm_fields * max(phys_i(4), 0)
      if (.not. (phys_i(2) == 0 .or. phys_i(2) == 1) .or. &
           .not. (phys_i(3) == 1 .or. phys_i(3) == 2) .or. phys_i(4) < 0 .or. &
           nv * rs + o0 - 4 /= elen .or. nv /= nexpect) then
        write(iom, '(a,i0,a,i0,a,i0,a,i0,a,i0)') ': record ', n + 3, ': bad physics record '// &
             '(NEOS=', phys_i(2), ', NINTVAR=', phys_i(3), ', NPTMASS=', phys_i(4), ', ', nv, &
             ' values for N=', n
        call fail(5, trim(filename)//trim(iom)//')')
        return
      end if
      do kv = 1, 2
        phys_r(kv) = real_at(eb(o0+1+(kv-1)*rs:o0+kv*rs), rs, swap)
      end do
      kv = 2
      if (phys_i(2) == 1) then
        allocate(molw(n))
        do c = 1, n
          kv = kv + 1
          molw(c) = real_at(eb(o0+1+(kv-1)*rs:o0+kv*rs), rs, swap)
        end do
      end if
      allocate(ptm(ptm_fields, phys_i(4)))
      do c = 1, phys_i(4)
        do nint = 1, ptm_fields
          kv = kv + 1
          ptm(nint, c) = real_at(eb(o0+1+(kv-1)*rs:o0+kv*rs), rs, swap)
        end do
      end do
      if (.not. all(ieee_is_finite(ptm))) then
        call fail(9, trim(filename)//': physics record: a point mass value is not finite')
        return
      end if
      if (.not. (all(ieee_is_finite(phys_r)) .and. all(phys_r > 0))) then
        call fail(9, trim(filename)//': physics record: MUNIT='//repr_real(phys_r(1))// &
             ' RUNIT='//repr_real(phys_r(2))//' must be finite and > 0')
        return
      end if
      if (allocated(molw)) then
        do kv = 1, n
          if (.not. (ieee_is_finite(molw(kv)) .and. molw(kv) > 0)) then
            write(iom, '(a,i0,a)') ': particle ', kv, ': MOLWEIGHT='//repr_real(molw(kv))// &
                 ' must be finite and > 0'
            call fail(9, trim(filename)//trim(iom))
            return
          end if
        end do
      end if
    end subroutine parse_physics_record

  end subroutine read_dump_file

  !> An int32 from 4 bytes, optionally byte-swapped.
  pure integer function marker(b, swap)
    integer(int8), intent(in) :: b(4)
    logical, intent(in) :: swap
    if (swap) then
      marker = transfer(b(4:1:-1), 0_i4)
    else
      marker = transfer(b, 0_i4)
    end if
  end function marker

  !> A real of `rs` bytes (4 or 8), optionally byte-swapped, as real(dp).
  pure real(dp) function real_at(b, rs, swap)
    integer, intent(in) :: rs
    integer(int8), intent(in) :: b(rs)
    logical, intent(in) :: swap
    integer(int8) :: c(rs)
    if (swap) then
      c = b(rs:1:-1)
    else
      c = b
    end if
    if (rs == 4) then
      real_at = real(transfer(c, 0.0_sp), dp)
    else
      real_at = transfer(c, 0.0_dp)
    end if
  end function real_at

end module dump_io
