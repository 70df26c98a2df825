!> timing: wall-clock time of the run by phase (README "Performance"), measured with
!> MPI_Wtime on every rank.
!>
!> Phases: NENE (neighbour lists), RHOS (densities), VDOTS hydro (pressure and AV
!> accelerations, ADOTS), QGRAV (self-gravity with its FFT and its own MPI, radiation
!> reaction), I/O (dumps, history files, ENOUT), comm (the all-reduces of module
!> parallel), other (everything else of an iteration: TSTEP, drifts and kicks, ADJUST,
!> RELAX, checks) and setup (INIT: the setup, the first NENE, LFSTART; kept out of the
!> per-iteration figures).
!>
!> Exclusive accounting with a small stack: timer_push(phase) charges the time since
!> the last push/pop to the phase on top of the stack and puts `phase` on top;
!> timer_pop() charges the top phase and removes it. Communication inside NENE is
!> therefore communication, not NENE, and the phases add up to the wall time spent
!> inside the outermost push/pop (the driver wraps each iteration in ph_other). While
!> the bottom of the stack is ph_setup everything is charged to setup. Time outside
!> every push (depth 0) is not charged: between iterations the caller is in control.
!>
!> Cheap (one MPI_Wtime per push or pop, no communication) and harmless before
!> timers_init: the stack is tracked but no clock is read (MPI may not be up). Pops
!> without a push are ignored. The report (timers_report) and timers_values with
!> reduce = .true. are collective over the communicator given to timers_init.
!> Depends on kinds and mpi only (module parallel itself is timed as ph_comm).
module timing
  use mpi, only: MPI_Wtime, MPI_Allreduce, MPI_Comm_size, MPI_Comm_rank, MPI_IN_PLACE, &
       MPI_DOUBLE_PRECISION, MPI_MAX, MPI_SUM, MPI_COMM_NULL
  use, intrinsic :: iso_fortran_env, only: output_unit
  use kinds, only: dp
  use threads, only: nthreads, pair_loops, contested_loops
  implicit none
  private

  !> Phase numbers (the order of timers_values, of api sc_timers and of
  !> starcrash.driver.TIMER_PHASES). The first nphase_iter are the per-iteration phases.
  integer, parameter, public :: ph_nene = 1, ph_rhos = 2, ph_hydro = 3, ph_grav = 4, &
       ph_io = 5, ph_comm = 6, ph_other = 7, ph_setup = 8
  integer, parameter, public :: nphase_iter = 7, nphase = 8
  character(len=11), parameter, public :: phase_name(nphase) = [character(len=11) :: &
       'NENE', 'RHOS', 'VDOTS hydro', 'QGRAV', 'I/O', 'comm', 'other', 'setup']

  !> When the driver prints the table: -1 unless QUIET (default), 0 never, 1 always.
  integer, public :: timer_print = -1

  public :: timer_push, timer_pop, timers_init, timers_reset, timers_begin_iterations
  public :: timer_iteration, timed_iterations
  public :: timers_report, timers_values, timer_report_wanted

  integer, parameter :: maxdepth = 32
  integer :: stack(maxdepth) = 0
  integer :: depth = 0
  logical :: clock_on = .false.
  integer :: tcomm = MPI_COMM_NULL
  real(dp) :: t_last = 0         !< MPI_Wtime of the last push/pop (clock_on)
  real(dp) :: t_start = 0        !< MPI_Wtime of the start of the iterations
  real(dp) :: acc(nphase) = 0    !< seconds charged to each phase on this rank
  integer :: n_iter = 0          !< iterations counted since the start

contains

  !> Start timing on communicator `fcomm` (MPI is initialised): every phase to zero and
  !> an empty stack (a phase left open by an earlier run of this process is dropped).
  subroutine timers_init(fcomm)
    integer, intent(in) :: fcomm
    tcomm = fcomm
    clock_on = .true.
    depth = 0
    call timers_reset()
  end subroutine timers_init

  !> Every phase and the iteration count to zero; the wall clock of the report restarts.
  !> The stack is kept (a reset inside a push goes on charging the open phases).
  subroutine timers_reset()
    acc = 0
    n_iter = 0
    pair_loops = 0
    contested_loops = 0
    if (clock_on) then
      t_last = MPI_Wtime()
      t_start = t_last
    end if
  end subroutine timers_reset

  !> The iterations start now (the driver, at the end of INIT): the per-iteration phases,
  !> the iteration count and the wall clock restart; the setup seconds are kept.
  subroutine timers_begin_iterations()
    acc(1:nphase_iter) = 0
    n_iter = 0
    ! the pair loops counted in the report's threads line, over the same iterations
    pair_loops = 0
    contested_loops = 0
    if (clock_on) then
      t_last = MPI_Wtime()
      t_start = t_last
    end if
  end subroutine timers_begin_iterations

  !> Charge the time since the last push/pop to the phase on top of the stack.
  subroutine charge(now)
    real(dp), intent(in) :: now
    integer :: p
    if (depth > 0) then
      p = stack(min(depth, maxdepth))
      if (stack(1) == ph_setup) p = ph_setup
      acc(p) = acc(p) + (now - t_last)
    end if
    t_last = now
  end subroutine charge

  !> Enter `phase` (one of the ph_ parameters); the enclosing phase stops being charged.
  subroutine timer_push(phase)
    integer, intent(in) :: phase
    if (clock_on) call charge(MPI_Wtime())
    depth = depth + 1
    if (depth <= maxdepth) stack(depth) = max(1, min(phase, nphase))
  end subroutine timer_push

  !> Leave the phase on top of the stack (its time since the last push/pop is charged).
  subroutine timer_pop()
    if (depth <= 0) return
    if (clock_on) call charge(MPI_Wtime())
    depth = depth - 1
  end subroutine timer_pop

  !> One more iteration in the per-iteration figures (the driver, as MAINIT advances NIT).
  subroutine timer_iteration()
    n_iter = n_iter + 1
  end subroutine timer_iteration

  !> Whether the driver prints the table (the same on every rank): timer_print, and
  !> for timer_print = -1 the core's QUIET.
  logical function timer_report_wanted(quiet) result(wanted)
    logical, intent(in) :: quiet
    select case (timer_print)
    case (0)
      wanted = .false.
    case (1)
      wanted = .true.
    case default
      wanted = .not. quiet
    end select
  end function timer_report_wanted

  !> The iterations counted since the start of the iterations (this rank; the same on all).
  integer function timed_iterations()
    timed_iterations = n_iter
  end function timed_iterations

  !> The numbers since timers_init/timers_reset, in each of vlocal, vmax, vmean: seconds
  !> by phase (1:nphase, in the order of the ph_ parameters), then (nphase+1) the
  !> per-iteration total (phases 1..nphase_iter) and (nphase+2) the wall time since the
  !> start of the iterations (the end of INIT), all in seconds; niter = the iterations counted.
  !> The open phases are charged up to now first. With reduce (collective over the
  !> communicator of timers_init) vmax gets the maximum and vmean the mean over the
  !> ranks; without, both are this rank's values.
  subroutine timers_values(reduce, vlocal, vmax, vmean, niter, nranks)
    logical, intent(in) :: reduce
    real(dp), intent(out) :: vlocal(nphase + 2), vmax(nphase + 2), vmean(nphase + 2)
    integer, intent(out) :: niter, nranks
    real(dp) :: now
    integer :: ierr
    now = 0
    if (clock_on) then
      now = MPI_Wtime()
      call charge(now)
    end if
    vlocal(1:nphase) = acc
    vlocal(nphase + 1) = sum(acc(1:nphase_iter))
    vlocal(nphase + 2) = 0
    if (clock_on) vlocal(nphase + 2) = now - t_start
    vmax = vlocal
    vmean = vlocal
    niter = n_iter
    nranks = 1
    if (reduce .and. clock_on .and. tcomm /= MPI_COMM_NULL) then
      call MPI_Comm_size(tcomm, nranks, ierr)
      if (nranks > 1) then
        call MPI_Allreduce(MPI_IN_PLACE, vmax, nphase + 2, MPI_DOUBLE_PRECISION, MPI_MAX, &
             tcomm, ierr)
        call MPI_Allreduce(MPI_IN_PLACE, vmean, nphase + 2, MPI_DOUBLE_PRECISION, MPI_SUM, &
             tcomm, ierr)
        vmean = vmean / nranks
      end if
    end if
  end subroutine timers_values

  !> Print the table on rank 0 of the communicator of timers_init (collective). One line
  !> per phase: the mean and the maximum over the ranks of its seconds since the start
  !> of the iterations, the mean seconds per iteration and its share of the mean
  !> per-iteration total; then the total, the wall time since the end of INIT and the
  !> setup (INIT) seconds, which are not in the total. `nit` and `t` (the iteration and
  !> time reached) go into the first line. The report itself is charged to I/O.
  subroutine timers_report(nit, t)
    integer, intent(in) :: nit
    real(dp), intent(in) :: t
    character(len=*), parameter :: row = '(3x,a11,2f12.4,f11.5,f7.1,a)'
    real(dp) :: vl(nphase + 2), vx(nphase + 2), vm(nphase + 2), tot
    integer :: niter, nranks, rank, ierr, p, nd
    call timer_push(ph_io)
    call timers_values(.true., vl, vx, vm, niter, nranks)
    rank = 0
    if (clock_on .and. tcomm /= MPI_COMM_NULL) call MPI_Comm_rank(tcomm, rank, ierr)
    if (rank == 0) then
      nd = max(niter, 1)
      tot = max(vm(nphase + 1), tiny(tot))
      flush(output_unit)
      write(output_unit, '(a,i0,a,es12.5,a,i0,a,a,i0,a,a,i0,a,a)') ' TIMING at NIT=', nit, ', T=', &
           t, ', ', niter, trim(merge(' iteration ', ' iterations', niter == 1)), ' on ', nranks, &
           trim(merge(' rank ', ' ranks', nranks == 1)), ' x ', nthreads, &
           trim(merge(' thread ', ' threads', nthreads == 1)), &
           ': wall seconds by phase (mean, max over ranks), mean s/it, %'
      do p = 1, nphase_iter
        write(output_unit, row) phase_name(p), vm(p), vx(p), vm(p) / nd, 100 * vm(p) / tot, '%'
      end do
      write(output_unit, '(3x,a11,2f12.4,f11.5,f7.1,a)') 'total      ', vm(nphase + 1), &
           vx(nphase + 1), vm(nphase + 1) / nd, 100.0_dp, '%  (wall '//seconds(vx(nphase + 2)) &
           //' s; setup '//seconds(vx(ph_setup))//' s, not in the total)'
      if (nthreads > 1) write(output_unit, '(3x,a,i0,a,i0,a)') 'threads: ', contested_loops, &
           ' of ', pair_loops, ' pair loops had contested windows (neighbours far apart in '// &
           'the particle numbering: their sums recorded and replayed in order)'
      flush(output_unit)
    end if
    call timer_pop()
  end subroutine timers_report

  !> Seconds as '12.3456' (F0.4 with the leading zero gfortran leaves out).
  function seconds(x) result(str)
    real(dp), intent(in) :: x
    character(len=:), allocatable :: str
    character(len=32) :: buf
    write(buf, '(f0.4)') x
    str = trim(buf)
    if (str(1:1) == '.') str = '0'//str
  end function seconds

end module timing
