!> signals: SIGTERM and SIGINT for the command-line program starcrash.x.
!>
!> Batch systems send SIGTERM before a time limit and a user presses Ctrl-C
!> (SIGINT); either should end a run with a fresh restart.sph, not lose the
!> iterations since the last checkpoint (README, "Differences from StarCrash 1.0";
!> the original died wherever it was). The handler only records the signal in a
!> volatile flag, which is async-signal-safe; the main loop of starcrash.x looks at
!> the flag once per iteration, the ranks agree on it by an all-reduce (MPI_MAX),
!> and then restart.sph is written and the run stops with exit code 128 + signal
!> (130 for SIGINT, 143 for SIGTERM, the shell convention for "ended by a signal",
!> so a job script can tell an interrupted run from a finished one).
!> The handler also puts the default action back, so a second signal ends the
!> process at once (the dumps are atomic, so that is safe too).
!>
!> When standard output is not a regular file and the process runs under an MPI
!> launcher (mpirun gives the ranks a pty or a pipe), or is a pipe (`starcrash.x |
!> tee log`), the handler also points it at /dev/null (open(2) and dup2(2) are
!> async-signal-safe): once mpirun has a SIGTERM or SIGINT it stops draining the
!> ranks' output, and rank 0, which prints ~1.5 kB per iteration, would block in a
!> write before it reached the flag (and be SIGKILLed); a `tee` killed by the same
!> Ctrl-C would make the next write end the run with SIGPIPE. The last lines of the
!> log are lost then, which nobody would have seen anyway; a terminal of a process
!> started without a launcher, and a regular file, are left alone.
!>
!> SIGXFSZ (a file size limit, `ulimit -f`, exceeded) is ignored, so that the write
!> fails with EFBIG and dump_io reports it in one line like a full disk and keeps the
!> old file (by default the process would be killed, by libgfortran's handler).
!>
!> A watchdog bounds the clean stop: the handler also arms alarm(2) for the stop grace
!> (set_stop_grace: starcrash.x gives 5 s plus three times its longest iteration so far),
!> and if the stop has not happened by then -- a rank that died (out of memory, a node
!> failure) leaves the others waiting in a collective for ever, and mpirun's SIGTERM to
!> the survivors only sets the flag -- SIGALRM ends the process at once with 128 +
!> signal (the dumps are atomic; restart.sph is the last checkpoint). Without it, mpirun
!> with a raised odls_base_sigkill_timeout (README) would hold the allocation for twice
!> that timeout before its SIGKILL.
!>
!> Only starcrash_main installs the handlers: when the core runs inside Python
!> (the f2py api), Python keeps its own SIGINT handling (KeyboardInterrupt).
!> The numbers are those of Linux: SIGINT = 2, SIGALRM = 14, SIGTERM = 15, SIGXFSZ = 25.
module signals
  use, intrinsic :: iso_c_binding, only: c_int, c_long, c_char, c_funptr, c_funloc, &
       c_null_funptr, c_null_char, c_intptr_t
  implicit none
  private

  integer(c_int), parameter, public :: sigint = 2, sigterm = 15
  integer(c_int), parameter :: sigxfsz = 25, sigalrm = 14
  !> SIG_IGN is the handler address 1
  integer(c_intptr_t), parameter :: sig_ign = 1

  !> The last signal received (0: none). Written by the handler, hence volatile.
  integer(c_int), volatile :: received = 0
  !> stdout is a pipe: the handler sends it to /dev/null (decided at installation)
  logical :: redirect_stdout = .false.
  character(kind=c_char, len=10), parameter :: devnull = '/dev/null'//c_null_char
  !> seconds the clean stop may take after a signal before the watchdog ends the process
  integer(c_int), volatile :: grace = 60
  character(kind=c_char, len=*), parameter :: watchdog_msg = 'starcrash.x: no clean stop '// &
       'within the grace time after the signal (a rank died?): exiting; restart.sph holds '// &
       'the last checkpoint'//achar(10)

  public :: install_stop_handlers, signal_received, set_stop_grace

  interface
    function c_signal(signum, handler) bind(c, name='signal') result(old)
      import :: c_int, c_funptr
      integer(c_int), value :: signum
      type(c_funptr), value :: handler
      type(c_funptr) :: old
    end function c_signal
    function c_signal_ign(signum, handler) bind(c, name='signal') result(old)
      import :: c_int, c_intptr_t
      integer(c_int), value :: signum
      integer(c_intptr_t), value :: handler
      integer(c_intptr_t) :: old
    end function c_signal_ign
    function c_isatty(fd) bind(c, name='isatty') result(r)
      import :: c_int
      integer(c_int), value :: fd
      integer(c_int) :: r
    end function c_isatty
    function c_lseek(fd, offset, whence) bind(c, name='lseek') result(r)
      import :: c_int, c_long
      integer(c_int), value :: fd, whence
      integer(c_long), value :: offset
      integer(c_long) :: r
    end function c_lseek
    ! open(2) is variadic; without O_CREAT the mode is never read
    function c_open(path, flags) bind(c, name='open') result(fd)
      import :: c_int, c_char
      character(kind=c_char), intent(in) :: path(*)
      integer(c_int), value :: flags
      integer(c_int) :: fd
    end function c_open
    function c_dup2(oldfd, newfd) bind(c, name='dup2') result(r)
      import :: c_int
      integer(c_int), value :: oldfd, newfd
      integer(c_int) :: r
    end function c_dup2
    function c_close(fd) bind(c, name='close') result(r)
      import :: c_int
      integer(c_int), value :: fd
      integer(c_int) :: r
    end function c_close
    function c_alarm(seconds) bind(c, name='alarm') result(r)
      import :: c_int
      integer(c_int), value :: seconds
      integer(c_int) :: r
    end function c_alarm
    function c_write(fd, buf, n) bind(c, name='write') result(r)
      import :: c_int, c_char, c_long
      integer(c_int), value :: fd
      character(kind=c_char), intent(in) :: buf(*)
      integer(c_long), value :: n
      integer(c_long) :: r
    end function c_write
    subroutine c_exit_now(status) bind(c, name='_exit')
      import :: c_int
      integer(c_int), value :: status
    end subroutine c_exit_now
  end interface

contains

  !> Install the flag-setting handler for SIGINT and SIGTERM.
  subroutine install_stop_handlers()
    type(c_funptr) :: old
    integer(c_intptr_t) :: old_ign
    integer :: k, st
    character(len=20), parameter :: launcher_vars(3) = [character(len=20) :: &
         'OMPI_COMM_WORLD_SIZE', 'PMIX_RANK', 'PMI_RANK']
    logical :: launched
    received = 0
    launched = .false.
    do k = 1, size(launcher_vars)
      call get_environment_variable(trim(launcher_vars(k)), status=st)
      if (st == 0) launched = .true.
    end do
    ! a regular file is seekable; a pipe, socket or pty is not
    redirect_stdout = c_lseek(1_c_int, 0_c_long, 1_c_int) < 0 .and. &
         (launched .or. c_isatty(1_c_int) == 0)
    old = c_signal(sigint, c_funloc(on_signal))
    old = c_signal(sigterm, c_funloc(on_signal))
    old = c_signal(sigalrm, c_funloc(on_alarm))
    old_ign = c_signal_ign(sigxfsz, sig_ign)
  end subroutine install_stop_handlers

  !> The watchdog's grace after a stop signal, in whole seconds (at least 1).
  subroutine set_stop_grace(seconds)
    integer, intent(in) :: seconds
    grace = int(max(1, seconds), c_int)
  end subroutine set_stop_grace

  !> The signal received since install_stop_handlers (0: none).
  integer function signal_received()
    signal_received = int(received)
  end function signal_received

  !> The handler: record the signal, restore the default action and, for a piped
  !> stdout, send it to /dev/null (signal, open, dup2 and close are async-signal-safe,
  !> POSIX.1-2008); nothing else.
  subroutine on_signal(signum) bind(c)
    integer(c_int), value :: signum
    integer(c_int), parameter :: o_wronly = 1
    type(c_funptr) :: old
    integer(c_int) :: fd, r
    received = signum
    old = c_signal(signum, c_null_funptr)   ! SIG_DFL is the null pointer
    r = c_alarm(grace)
    if (redirect_stdout) then
      fd = c_open(devnull, o_wronly)
      if (fd >= 0) then
        r = c_dup2(fd, 1_c_int)
        r = c_close(fd)
      end if
    end if
  end subroutine on_signal

  !> The watchdog: the clean stop did not happen within the grace time. write(2) and
  !> _exit(2) are async-signal-safe.
  subroutine on_alarm(signum) bind(c)
    integer(c_int), value :: signum
    integer(c_long) :: r
    if (signum /= sigalrm .or. received == 0) return
    r = c_write(2_c_int, watchdog_msg, int(len(watchdog_msg), c_long))
    call c_exit_now(128_c_int + received)
  end subroutine on_alarm

end module signals
