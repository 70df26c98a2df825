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
!> Only starcrash_main installs the handlers: when the core runs inside Python
!> (the f2py api), Python keeps its own SIGINT handling (KeyboardInterrupt).
!> The numbers are those of Linux (and every other POSIX system in use):
!> SIGINT = 2, SIGTERM = 15.
module signals
  use, intrinsic :: iso_c_binding, only: c_int, c_funptr, c_funloc, c_null_funptr
  implicit none
  private

  integer(c_int), parameter, public :: sigint = 2, sigterm = 15

  !> The last signal received (0: none). Written by the handler, hence volatile.
  integer(c_int), volatile :: received = 0

  public :: install_stop_handlers, signal_received

  interface
    function c_signal(signum, handler) bind(c, name='signal') result(old)
      import :: c_int, c_funptr
      integer(c_int), value :: signum
      type(c_funptr), value :: handler
      type(c_funptr) :: old
    end function c_signal
  end interface

contains

  !> Install the flag-setting handler for SIGINT and SIGTERM.
  subroutine install_stop_handlers()
    type(c_funptr) :: old
    received = 0
    old = c_signal(sigint, c_funloc(on_signal))
    old = c_signal(sigterm, c_funloc(on_signal))
  end subroutine install_stop_handlers

  !> The signal received since install_stop_handlers (0: none).
  integer function signal_received()
    signal_received = int(received)
  end function signal_received

  !> The handler: record the signal and restore the default action (signal(2) is
  !> async-signal-safe, POSIX.1-2008), nothing else.
  subroutine on_signal(signum) bind(c)
    integer(c_int), value :: signum
    type(c_funptr) :: old
    received = signum
    old = c_signal(signum, c_null_funptr)   ! SIG_DFL is the null pointer
  end subroutine on_signal

end module signals
