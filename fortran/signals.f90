!> signals: SIGTERM and SIGINT for the command-line program starcrash.x.
!>
!> Batch systems send SIGTERM before a time limit and a user presses Ctrl-C
!> (SIGINT); either should end a run with a fresh restart.sph, not lose the
!> iterations since the last checkpoint (README, "Differences from StarCrash 1.0";
!> the original died wherever it was). The handler only records the signal in a
!> volatile flag, which is async-signal-safe; the main loop of starcrash.x looks at
!> the flag once per iteration, the ranks agree on it by an all-reduce (MPI_MAX),
!> and then restart.sph is written and the run stops with exit code 128 + signal
!> (130 for SIGINT, 143 for SIGTERM, 138 for SIGUSR1, the shell convention for "ended by a signal",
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
!> SIGUSR1 is what mpirun forwards to the ranks unchanged (`kill -USR1 <mpirun pid>`;
!> SLURM: --signal=USR1@120): a clean stop under mpirun that needs no raised
!> odls_base_sigkill_timeout, which keeps mpirun's quick end of a job whose rank died
!> (SIGTERM, then SIGKILL after that timeout: about 2 s by default; README).
!>
!> SIGXFSZ (a file size limit, `ulimit -f`, exceeded) is ignored, so that the write
!> fails with EFBIG and dump_io reports it in one line like a full disk and keeps the
!> old file (by default the process would be killed, by libgfortran's handler).
!>
!> Only starcrash_main installs the handlers: when the core runs inside Python
!> (the f2py api), Python keeps its own SIGINT handling (KeyboardInterrupt).
!> The numbers are those of Linux: SIGINT = 2, SIGUSR1 = 10, SIGTERM = 15, SIGXFSZ = 25.
module signals
  use, intrinsic :: iso_c_binding, only: c_int, c_long, c_char, c_funptr, c_funloc, &
       c_null_funptr, c_null_char, c_intptr_t
  use posix, only: c_open, c_close, c_dup2
  implicit none
  private

  integer(c_int), parameter, public :: sigint = 2, sigterm = 15, sigusr1 = 10
  integer(c_int), parameter :: sigxfsz = 25
  !> SIG_IGN is the handler address 1
  integer(c_intptr_t), parameter :: sig_ign = 1

  !> The last signal received (0: none). Written by the handler, hence volatile.
  integer(c_int), volatile :: received = 0
  !> stdout is a pipe: the handler sends it to /dev/null (decided at installation)
  logical :: redirect_stdout = .false.
  character(kind=c_char, len=10), parameter :: devnull = '/dev/null'//c_null_char

  public :: install_stop_handlers, signal_received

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
  end interface

contains

  !> Install the flag-setting handler for SIGINT, SIGTERM and SIGUSR1.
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
    old = c_signal(sigusr1, c_funloc(on_signal))
    old_ign = c_signal_ign(sigxfsz, sig_ign)
  end subroutine install_stop_handlers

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
    if (redirect_stdout) then
      fd = c_open(devnull, o_wronly)
      if (fd >= 0) then
        r = c_dup2(fd, 1_c_int)
        r = c_close(fd)
      end if
    end if
  end subroutine on_signal

end module signals
