!> driver: INIT, MAINIT and the main loop of MAIN (spec §8.6, §8.7, §9.13), callable
!> from starcrash.x and from Python (api) with a communicator given by the caller:
!> nothing here initialises or finalises MPI.
!>
!>   driver_start  - INIT: a new run by INAME, or a restart from a dump
!>   driver_step   - one MAINIT (TSTEP, ADVANCE, ADJUST, NIT+1, CHECKPT, OUTPUT),
!>                   then the relaxation-off switch and the end test of MAIN
!>   driver_finish - close the history files and free the core
!> Files are read and written in the current working directory (the run folder).
module driver
  use kinds, only: dp
  use params, only: tf, dtout, gam, nnopt, nav, alpha, beta, eta2, ngr, xgrmin, xgrmax, ygrmin, &
       ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, hmin, hmax, nrelax, trelax, sep0, &
       ngravrad, sol, ngrav, treloff, quiet
  use state, only: npart, t, nit, nout, omega2, initgr, x, y, vx, vy, vz
  use parallel, only: parallel_init, gravquant, is_root
  use kernel, only: tabulinit
  use neighbours, only: nene, adjust
  use integrator, only: tstep, advance
  use gravity_fft, only: qgrav_setup, qgrav_release
  use setups, only: run_setup
  use dump_io, only: read_restart, checkpt
  use history_io, only: history_open, history_close, output
  implicit none
  private
  public :: driver_start, driver_step, driver_finish

contains

  !> INIT (spec §9.13). restart_file = '' starts a new run with setup `code`,
  !> otherwise the run continues from that dump. ierr /= 0 and a one-line message on failure.
  !> open_history = .false. skips opening (and so truncating) the history files.
  subroutine driver_start(fcomm, code, restart_file, ierr, errmsg, open_history)
    integer, intent(in) :: fcomm
    character(len=*), intent(in) :: code, restart_file
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    logical, intent(in), optional :: open_history

    call parallel_init(fcomm)
    initgr = 0
    omega2 = 0
    call tabulinit()
    if (ngr > 0) call qgrav_setup(fcomm, ngrav)
    if (len_trim(restart_file) > 0) then
      call read_restart(trim(restart_file), ierr, errmsg)
      if (ierr /= 0) return
      omega2 = 0
      call gravquant(npart)
    else
      call run_setup(code(1:3), ierr, errmsg)
      if (ierr /= 0) return
    end if
    call nene(.not. quiet)
    if (is_root() .and. .not. quiet) call print_parameters()
    ierr = 0
    if (present(open_history)) then
      if (.not. open_history) return
    end if
    call history_open()
  end subroutine driver_start

  !> One iteration (MAINIT, spec §8.6) and the checks that follow it in MAIN (§8.7).
  subroutine driver_step(done)
    logical, intent(out) :: done
    real(dp) :: omega
    call tstep()
    call advance()
    call adjust()
    nit = nit + 1
    call checkpt()
    call output()
    if (t >= treloff .and. nrelax >= 1) then
      if (is_root() .and. .not. quiet) write(*, '(a)') ' MAIN: relaxation off'
      ! rigid rotation in the inertial frame (v = 0 for a single star, OMEGA2 = 0)
      omega = sqrt(omega2)
      vx(1:npart) = -omega * y(1:npart)
      vy(1:npart) = omega * x(1:npart)
      vz(1:npart) = 0
      nrelax = 0
      trelax = 0
      omega2 = 0
    end if
    done = (t >= tf)
    if (done .and. is_root() .and. .not. quiet) write(*, '(a,es16.8)') ' MAIN: end of integration, t=', t
  end subroutine driver_step

  subroutine driver_finish()
    call history_close()
    call qgrav_release()
  end subroutine driver_finish

  subroutine print_parameters()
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
  end subroutine print_parameters

end module driver
