!> driver: INIT, MAINIT and the main loop of MAIN (spec §8.6, §8.7, §9.13), callable
!> from starcrash.x and from Python (api) with a communicator given by the caller:
!> nothing here initialises or finalises MPI.
!>
!>   driver_start  - INIT: a new run by INAME, or a restart from a dump
!>   driver_step   - one MAINIT (TSTEP, ADVANCE, ADJUST, NIT+1, OUTPUT), then the
!>                   relaxation-off switch, CHECKPT and the end test of MAIN
!>   driver_checkpoint - write restart.sph now (starcrash.x on SIGTERM/SIGINT)
!>   driver_finish - print the timing table, close the history files and free the core
!> Files are read and written in the current working directory (the run folder).
!>
!> Reliability (README, "Differences from StarCrash 1.0"):
!> * restart.sph is written at the very end of an iteration (the original wrote it
!>   before OUTPUT), every NITCH iterations and, with CHECKMIN > 0, also when CHECKMIN
!>   minutes of wall-clock time have passed since the last one (MPI_Wtime on rank 0,
!>   the decision broadcast so that every rank agrees). It then holds exactly the
!>   state the next iteration starts from: with DUMPBYTES = 8 a restart reproduces the
!>   uninterrupted run bit for bit (with NAV > 0 thanks to restart.aux, which holds the
!>   AV signal speeds of the first TSTEP that the legacy layout has no room for).
!> * a restart continues the history files (history_open with the restart time).
!> * a restart from a dump written with NRELAX = 0 at T >= TRELOFF keeps relaxation
!>   off whatever NRELAX sph.input gives (sane §11 B22: the original ran one more
!>   relaxation step and reset the velocities to rigid rotation at every such restart).
!> * after ADVANCE the positions, velocities, h, density and entropy are checked for
!>   NaN/Inf; the first bad particle stops the run (exit code 3) after the state is
!>   written to crash_NNNNNN.sph (NNNNNN = NIT; 8-byte reals), a name no restart or
!>   outNNN.sph can be confused with.
!>
!> Timing (module timing, README "Performance"): driver_start runs under ph_setup (not
!> in the per-iteration figures), each driver_step under ph_other, so everything an
!> iteration does that no inner phase claims counts as "other". The table of seconds by
!> phase is printed (rank 0, collective) after each outNNN.sph before the last and by
!> driver_finish, unless QUIET (timing.timer_print can force it on or off).
module driver
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite, ieee_is_nan
  use mpi, only: MPI_Wtime, MPI_Bcast, MPI_LOGICAL, MPI_INTEGER
  use kinds, only: dp
  use params, only: tf, dtout, gam, nnopt, nav, alpha, beta, eta2, ngr, xgrmin, xgrmax, ygrmin, &
       ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, hmin, hmax, nrelax, trelax, sep0, &
       ngravrad, sol, ngrav, treloff, quiet, checkmin, nitch, ngradh, nintvar
  use state, only: npart, t, dt, nit, nout, omega2, initgr, x, y, z, vx, vy, vz, hp, rho, a, &
       vxdot, vydot, vzdot, nptm, ptm_x, ptm_y, ptm_vx, ptm_vy, ptm_vz, user_number, slot_number
  use particle_order, only: order_particles, reorder_every
  use, intrinsic :: iso_fortran_env, only: error_unit
  use threads, only: nthreads, threads_warning
  use parallel, only: parallel_init, gravquant, is_root, comm, nprocs, n_lower, n_upper, &
       max_reduce_int, stop_run, repr_real
  use kernel, only: tabulinit
  use eos, only: csound
  use density, only: pressure_factors
  use neighbours, only: nene, adjust, reset_neighbour_warning
  use integrator, only: tstep, advance
  use viscosity, only: switch_resume, switch_from_local
  use gradh, only: gradh_start_run
  use gravity_fft, only: qgrav_setup, qgrav_release
  use setups, only: run_setup
  use dump_io, only: read_restart, read_restart_aux, checkpt, dump, dump_hdr_i, dump_realsize
  use history_io, only: history_open, history_close, output
  use timing, only: timers_init, timers_begin_iterations, timer_push, timer_pop, &
       timer_iteration, timers_report, timed_iterations, timer_report_wanted, ph_setup, &
       ph_other, ph_comm
  implicit none
  private
  public :: driver_start, driver_step, driver_finish, driver_checkpoint

  !> MPI_Wtime (rank 0) of the last restart.sph, for CHECKMIN.
  real(dp) :: last_checkpoint_wtime = 0
  !> NIT of the last restart.sph written (-1: none in this run)
  integer :: last_checkpoint_nit = -1
  !> the next step is the first of a run resumed from a dump without restart.aux's order (an
  !> outNNN.sph): the dump it writes is that dump again, and the particle order stays
  logical :: rewrites_dump = .false.

contains

  !> INIT (spec §9.13). restart_file = '' starts a new run with setup `code`,
  !> otherwise the run continues from that dump. ierr /= 0 and a one-line message on failure.
  !> open_history = .false. skips opening (and so truncating) the history files.
  !> Timed as setup; the per-iteration timers start when it returns.
  subroutine driver_start(fcomm, code, restart_file, ierr, errmsg, open_history)
    integer, intent(in) :: fcomm
    character(len=*), intent(in) :: code, restart_file
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    logical, intent(in), optional :: open_history
    call timers_init(fcomm)
    call timer_push(ph_setup)
    call start_run(fcomm, code, restart_file, ierr, errmsg, open_history)
    call timer_pop()
    call timers_begin_iterations()
  end subroutine driver_start

  !> The work of driver_start (INIT).
  subroutine start_run(fcomm, code, restart_file, ierr, errmsg, open_history)
    integer, intent(in) :: fcomm
    character(len=*), intent(in) :: code, restart_file
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    logical, intent(in), optional :: open_history

    logical :: restart, found_aux
    integer, allocatable :: saved_order(:)

    call parallel_init(fcomm)
    if (is_root() .and. len(threads_warning()) > 0) then
      write(error_unit, '(a)') 'starcrash: '//threads_warning()
      flush(error_unit)
    end if
    call reset_neighbour_warning()
    initgr = 0
    omega2 = 0
    call tabulinit()
    if (ngr > 0) call qgrav_setup(fcomm, ngrav)
    restart = len_trim(restart_file) > 0
    found_aux = .false.
    if (restart) then
      call read_restart(trim(restart_file), ierr, errmsg)
      if (ierr /= 0) return
      ! the AV signal speeds of the last iteration (8-byte checkpoints), for an exact
      ! first TSTEP; restart.aux sits next to the dump
      if (dump_realsize == 8) then
        call read_restart_aux(aux_name(trim(restart_file)), found_aux, saved_order)
        if (nav > 0 .and. .not. found_aux .and. is_root() .and. .not. quiet) write(*, '(a)') &
             ' INIT: no matching restart.aux: the first step after this restart uses no AV '// &
             'signal speeds (not bit-exact)'
      end if
      ! the Cullen-Dehnen alpha_i and div v history (restart.aux), else alpha_i = ALPHA
      if (nav == 4) call switch_resume(found_aux)
      if (ngradh == 1) call gradh_start_run(found_aux)
      ! NINTVAR = 2: the sound speeds of the first TSTEP come from u and the dump's rho
      if (nintvar == 2) call pressure_factors()
      omega2 = 0
      call gravquant(npart)
      ! Sane B22: the dump was written in the dynamical phase (its NRELAX is 0 and it
      ! is past TRELOFF), so the relaxation-off switch has already happened.
      if (nrelax >= 1 .and. t >= treloff .and. dump_hdr_i(8) == 0) then
        if (is_root() .and. .not. quiet) write(*, '(a,i0,a)') ' INIT: the dump is past TRELOFF '// &
             'and was written with NRELAX=0: relaxation stays off (sph.input NRELAX=', nrelax, &
             ' not used)'
        nrelax = 0
        trelax = 0
      end if
    else
      call run_setup(code(1:3), ierr, errmsg)
      if (ierr /= 0) return
      call gradh_start_run(.false.)
    end if
    ! PARTICLEORDER = 1: the memory order of the run that wrote restart.aux, else one from the
    ! positions read or set up
    if (allocated(saved_order)) then
      call order_particles(saved_order)
    else
      call order_particles()
    end if
    rewrites_dump = restart .and. .not. allocated(saved_order)
    call nene(.not. quiet)
    if (is_root() .and. .not. quiet) call print_parameters()
    ierr = 0
    if (is_root()) last_checkpoint_wtime = MPI_Wtime()
    last_checkpoint_nit = -1
    if (present(open_history)) then
      if (.not. open_history) return
    end if
    if (restart) then
      call history_open(restart_time=t)
    else
      call history_open()
    end if
  end subroutine start_run

  !> One iteration (MAINIT, spec §8.6) and the checks that follow it in MAIN (§8.7).
  !> Collective: every rank calls it. Timed as ph_other (the inner phases apart) and
  !> counted as one iteration of the timing table.
  subroutine driver_step(done)
    logical, intent(out) :: done
    if (t >= tf) then
      ! a restart from the end of a finished run: nothing to do (the original ran one
      ! zero-length step and rewrote the last dump)
      if (is_root() .and. .not. quiet) write(*, '(a,es16.8,a)') ' MAIN: T=', t, &
           ' >= TF already; nothing to do'
      done = .true.
      return
    end if
    call timer_push(ph_other)
    call step(done)
    call timer_pop()
  end subroutine driver_step

  !> The work of driver_step.
  subroutine step(done)
    logical, intent(out) :: done
    real(dp) :: omega
    logical :: timed
    integer :: nout_before
    call tstep()
    if (.not. ieee_is_finite(dt)) call stop_bad_step()
    call advance()
    call check_finite()
    ! NGRADH = 1 solves h with the density (module gradh); ADJUST is StarCrash 1.0's rule
    if (ngradh == 0) call adjust()
    nit = nit + 1
    call timer_iteration()
    nout_before = nout
    call output()
    ! the table after each outNNN.sph; the last one is followed by driver_finish's
    if (nout /= nout_before .and. t < tf .and. timer_report_wanted(quiet)) &
         call timers_report(nit, t)
    if (t >= treloff .and. nrelax >= 1) then
      if (is_root() .and. .not. quiet) write(*, '(a)') ' MAIN: relaxation off'
      ! rigid rotation in the inertial frame (v = 0 for a single star, OMEGA2 = 0)
      omega = sqrt(omega2)
      vx(1:npart) = -omega * y(1:npart)
      vy(1:npart) = omega * x(1:npart)
      vz(1:npart) = 0
      if (nptm > 0) then
        ptm_vx = -omega * ptm_y
        ptm_vy = omega * ptm_x
        ptm_vz = 0
      end if
      nrelax = 0
      trelax = 0
      omega2 = 0
      ! the AV comes on now: the Cullen-Dehnen alpha_i from the relaxed flow, not ALPHA
      if (nav == 4) call switch_from_local()
    end if
    ! PARTICLEORDER = 1: the memory order is renewed from the positions at fixed iterations and
    ! after each outNNN.sph, never at a checkpoint (NITCH and CHECKMIN change no result):
    ! restart.aux keeps it for a run resumed from restart.sph, a run resumed from outNNN.sph
    ! makes it from the dump's positions (as its writer did after writing it), and the first
    ! step of that run writes the same dump number again (B23), after which it keeps its order
    if ((nout /= nout_before .and. .not. rewrites_dump) .or. mod(nit, reorder_every) == 0) &
         call order_particles()
    rewrites_dump = .false.
    ! CHECKPT last, so that restart.sph is the state the next iteration starts from
    timed = .false.
    if (checkmin > 0) then
      if (is_root()) timed = (MPI_Wtime() - last_checkpoint_wtime >= 60.0_dp * checkmin)
      call share_logical(timed)
    end if
    if (timed .and. .not. (nitch > 0 .and. mod(nit, nitch) == 0)) then
      call driver_checkpoint('CHECKMIN')
    else if (nitch > 0 .and. mod(nit, nitch) == 0) then
      call checkpt()
      if (is_root()) last_checkpoint_wtime = MPI_Wtime()
      last_checkpoint_nit = nit
    end if
    done = (t >= tf)
    if (done .and. is_root() .and. .not. quiet) write(*, '(a,es16.8)') ' MAIN: end of integration, t=', t
  end subroutine step

  !> restart.aux beside `dumpfile` (the same folder).
  function aux_name(dumpfile) result(name)
    character(len=*), intent(in) :: dumpfile
    character(len=:), allocatable :: name
    integer :: islash
    islash = index(dumpfile, '/', back=.true.)
    name = dumpfile(1:islash)//'restart.aux'
  end function aux_name

  !> Write restart.sph now (collective), unless it already holds this iteration;
  !> `reason` goes into the CHECKPT message.
  subroutine driver_checkpoint(reason)
    character(len=*), intent(in) :: reason
    if (nit == last_checkpoint_nit) return
    call checkpt(force=.true., reason=reason)
    if (is_root()) last_checkpoint_wtime = MPI_Wtime()
    last_checkpoint_nit = nit
  end subroutine driver_checkpoint

  !> Rank 0's value of `flag` on every rank.
  subroutine share_logical(flag)
    logical, intent(inout) :: flag
    integer :: mpierr
    if (nprocs <= 1) return
    call timer_push(ph_comm)
    call MPI_Bcast(flag, 1, MPI_LOGICAL, 0, comm, mpierr)
    call timer_pop()
  end subroutine share_logical

  !> NaN/Inf check after ADVANCE (README, "Differences"): over this rank's owners,
  !> the lowest bad particle index (and quantity) agreed by a max-reduce of
  !> (N+1-i)*nq + (nq-q); on a bad value the state goes to crash_NNNNNN.sph (8-byte
  !> reals, NNNNNN = the iteration) and every rank stops with one line.
  subroutine check_finite()
    integer, parameter :: nq = 9
    character(len=*), parameter :: qname(nq) = [character(len=22) :: 'X (position)', &
         'Y (position)', 'Z (position)', 'VX (velocity)', 'VY (velocity)', 'VZ (velocity)', &
         'HP (smoothing length)', 'RHO (density)', 'A (entropy)']
    integer :: i, q, key(1), ibad, qbad, ios, mpierr
    real(dp) :: v(nq)
    character(len=32) :: fname
    character(len=512) :: msg, dmsg
    character(len=8) :: what

    key = 0
    do i = n_lower, n_upper
      v = [x(i), y(i), z(i), vx(i), vy(i), vz(i), hp(i), rho(i), a(i)]
      if (all(ieee_is_finite(v))) cycle
      do q = 1, nq
        if (.not. ieee_is_finite(v(q))) exit
      end do
      ! the lowest number in the user's numbering (slots may be in another order)
      key(1) = max(key(1), (npart + 1 - user_number(i)) * nq + (nq - q))
    end do
    call max_reduce_int(key)
    if (key(1) == 0) return

    ibad = npart + 1 - key(1) / nq
    qbad = nq - mod(key(1), nq)
    i = slot_number(ibad)
    v = [x(i), y(i), z(i), vx(i), vy(i), vz(i), hp(i), rho(i), a(i)]
    if (ieee_is_nan(v(qbad))) then
      what = 'NaN'
    else
      what = 'Inf'
    end if
    nit = nit + 1
    write(fname, '(a,i6.6,a)') 'crash_', nit, '.sph'
    call dump(trim(fname), 8, ios, dmsg)
    if (nprocs > 1) call MPI_Bcast(ios, 1, MPI_INTEGER, 0, comm, mpierr)
    if (ios == 0) then
      write(msg, '(a,a,a,a,i0,a,i0,a,es15.8,a,a)') trim(what), ' in ', trim(qname(qbad)), &
           ' of particle ', ibad, ' at NIT=', nit, ', T=', t, '; the state is in ', trim(fname)
    else
      write(msg, '(a,a,a,a,i0,a,i0,a,es15.8,a,a)') trim(what), ' in ', trim(qname(qbad)), &
           ' of particle ', ibad, ' at NIT=', nit, ', T=', t, '; writing the crash dump failed: ', &
           trim(dmsg)
    end if
    call stop_run(msg, 3)


  end subroutine check_finite

  !> TSTEP gave a NaN/Inf step (the state entering the step is bad: a negative or
  !> non-finite sound speed, h or acceleration): name the first particle whose time-step
  !> inputs are bad, write crash_NNNNNN.sph and stop every rank (exit code 3).
  subroutine stop_bad_step()
    integer :: i, ibad, ios, key(1), mpierr
    character(len=32) :: fname
    character(len=512) :: msg, dmsg
    real(dp) :: c2
    key = 0
    do i = n_lower, n_upper
      if (nintvar == 2) then
        c2 = csound(i)**2
      else
        c2 = gam * a(i) * rho(i)**(gam - 1.0_dp)
      end if
      if (.not. (ieee_is_finite(c2) .and. c2 >= 0 .and. ieee_is_finite(hp(i)) .and. &
           ieee_is_finite(vxdot(i)) .and. ieee_is_finite(vydot(i)) .and. &
           ieee_is_finite(vzdot(i)))) key(1) = max(key(1), npart + 1 - user_number(i))
    end do
    call max_reduce_int(key)
    nit = nit + 1
    write(fname, '(a,i6.6,a)') 'crash_', nit, '.sph'
    call dump(trim(fname), 8, ios, dmsg)
    if (nprocs > 1) call MPI_Bcast(ios, 1, MPI_INTEGER, 0, comm, mpierr)
    if (key(1) > 0) then
      ibad = npart + 1 - key(1)
      i = slot_number(ibad)
      write(msg, '(a,i0,a,a,a,a,a,a,a,a,a,i0,a,a)') 'TSTEP: DT is not finite: particle ', ibad, &
           ' has A=', repr_real(a(i)), ', RHO=', repr_real(rho(i)), ', HP=', &
           repr_real(hp(i)), ', VXDOT=', repr_real(vxdot(i)), ' at NIT=', nit, &
           '; the state is in ', trim(fname)
    else
      write(msg, '(a,i0,a,a)') 'TSTEP: DT is not finite at NIT=', nit, '; the state is in ', &
           trim(fname)
    end if
    if (ios /= 0) msg = trim(msg)//' (writing it failed: '//trim(dmsg)//')'
    call stop_run(msg, 3)
  end subroutine stop_bad_step

  !> End of a run (collective): the timing table of the iterations of this launch (when
  !> there were any and it is wanted), then the history files are closed.
  subroutine driver_finish()
    call finish_timing()
    call history_close()
    call qgrav_release()
  end subroutine driver_finish

  !> The timing table of driver_finish.
  subroutine finish_timing()
    if (.not. timer_report_wanted(quiet)) return
    if (timed_iterations() > 0) call timers_report(nit, t)
  end subroutine finish_timing

  subroutine print_parameters()
    use params, only: formulation_text
    write(*, '(a,es16.8,a,i10)') ' INIT: T=', t, '      NIT=', nit
    write(*, '(a)') ' INIT: PARAMETERS FOR THIS RUN:'
    write(*, '(a,i8,a,i4,a,es11.4,a,es11.4)') ' N=', npart, ' NNOPT=', nnopt, ' HMIN=', hmin, ' HMAX=', hmax
    write(*, '(a,f8.4,a,i4,a,f8.3)') ' DTOUT=', dtout, ' NOUT=', nout, ' TF=', tf
    write(*, '(a,f8.4,a,es11.4)') ' GAM=', gam, ' SEP0=', sep0
    write(*, '(a,i2,a,f6.2,a,f6.2,a,f7.4)') ' NAV=', nav, ' ALPHA=', alpha, ' BETA=', beta, ' ETA2=', eta2
    write(*, '(a,i4,a,es11.4,a,es11.4)') ' NGR=', ngr, ' XGRMIN=', xgrmin, ' XGRMAX=', xgrmax
    write(*, '(a,es11.4,a,es11.4)') '        YGRMIN=', ygrmin, ' YGRMAX=', ygrmax
    write(*, '(a,es11.4,a,es11.4)') '        ZGRMIN=', zgrmin, ' ZGRMAX=', zgrmax
    write(*, '(a,es11.4,a,es11.4,a,es11.4)') ' XGRLIM=', xgrlim, ' YGRLIM=', ygrlim, ' ZGRLIM=', zgrlim
    write(*, '(a,i2,a,es11.4,a,i2,a,es11.4)') ' NRELAX=', nrelax, ' TRELAX=', trelax, &
         ' NGRAVRAD=', ngravrad, ' SOL=', sol
    write(*, '(a,i5)') ' NGRAV=', ngrav
    write(*, '(a)') ' formulation: '//formulation_text()
    write(*, '(a,i0,a,a,i0,a)') ' parallel: ', nprocs, trim(merge(' rank ', ' ranks', nprocs == 1)), &
         ' x ', nthreads, trim(merge(' OpenMP thread ', ' OpenMP threads', nthreads == 1))
  end subroutine print_parameters

end module driver
