!> starcrash.x: the legacy command-line program. Run in a folder holding
!> sph.input and sph.init (a new run) or sph.input and restart.sph (a restart),
!> it behaves like the StarCrash 1.0 executable (spec §8.7, §9.13).
!>
!> Bad input stops every rank with a one-line message naming the file, the field and
!> the allowed values, and exit code 2, before any file is written (input_reader, then
!> params.check_input, then the dump and setup reads of driver_start).
!> SIGTERM/SIGINT/SIGUSR1 (module signals): at the end of the current iteration restart.sph
!> is written and the run stops with exit code 128 + signal (143, 130, 138). Under mpirun,
!> which turns SIGTERM/SIGINT into SIGTERM then SIGKILL after odls_base_sigkill_timeout
!> (1 s by default) but forwards SIGUSR1 unchanged: kill -USR1 <mpirun pid> (README).
!> Run-time failures (a NaN, the NNMAX memory guard, a failed dump) end with code 3.
program starcrash_main
  use mpi
  use, intrinsic :: iso_fortran_env, only: error_unit, output_unit
  use params, only: read_input_namelist, check_input, iname
  use state, only: nit, t
  use driver, only: driver_start, driver_step, driver_finish, driver_checkpoint
  use signals, only: install_stop_handlers, signal_received, sigint, sigterm, sigusr1
  use run_lock, only: take_run_lock, release_run_lock
  use input_reader, only: lint_input, lint_init, check_setup_files
  use timing, only: timer_push, timer_pop, ph_comm, ph_other
  implicit none
  integer :: ierr, ios, sig(1), rank, nranks
  character(len=512) :: errmsg
  character(len=1280) :: note
  character(len=3) :: code
  character(len=8) :: signame
  logical :: restart, done

  call MPI_Init(ierr)
  call MPI_Comm_rank(MPI_COMM_WORLD, rank, ierr)
  call MPI_Comm_size(MPI_COMM_WORLD, nranks, ierr)
  ! Every rank runs the same checks on the same files, so every rank takes the same
  ! decision without communication; only rank 0 speaks.
  call lint_input('sph.input', ios, errmsg)
  if (ios /= 0) call fail(errmsg)
  call read_input_namelist('sph.input', ios, errmsg)
  if (ios /= 0) call fail(errmsg)
  call check_input('sph.input', .false., ios, errmsg)
  if (ios /= 0) call fail(errmsg)
  inquire(file='restart.sph', exist=restart)
  if (.not. restart) then
    call lint_init('sph.init', code, ios, errmsg)
    if (ios /= 0) call fail(errmsg)
    call check_setup_files(code, 'sph.init', ios, errmsg)
    if (ios /= 0) call fail(errmsg)
    iname = code
  end if
  call check_input('sph.input', .not. restart, ios, errmsg)
  if (ios /= 0) call fail(errmsg)

  ! one run per folder: the lock before anything is written (module run_lock)
  call take_run_lock(MPI_COMM_WORLD, rank, 'starcrash.x', ios, errmsg, note)
  if (ios /= 0) call fail(errmsg)
  if (rank == 0 .and. len_trim(note) > 0) write(output_unit, '(a)') ' INIT: '//trim(note)

  call install_stop_handlers()
  if (restart) then
    call driver_start(MPI_COMM_WORLD, '   ', 'restart.sph', ios, errmsg)
  else
    call driver_start(MPI_COMM_WORLD, iname, '', ios, errmsg)
  end if
  if (ios /= 0) call fail(errmsg)
  done = .false.
  do while (.not. done)
    call driver_step(done)
    ! the ranks agree on a signal any of them received (timed as communication, so that
    ! the timing table covers the whole loop)
    sig(1) = signal_received()
    call timer_push(merge(ph_comm, ph_other, nranks > 1))
    call MPI_Allreduce(MPI_IN_PLACE, sig, 1, MPI_INTEGER, MPI_MAX, MPI_COMM_WORLD, ierr)
    call timer_pop()
    if (sig(1) /= 0 .and. .not. done) then
      signame = 'signal'
      if (sig(1) == sigterm) signame = 'SIGTERM'
      if (sig(1) == sigint) signame = 'SIGINT'
      if (sig(1) == sigusr1) signame = 'SIGUSR1'
      call driver_checkpoint(trim(signame))
      call driver_finish()
      if (rank == 0) then
        flush(output_unit)
        write(error_unit, '(a,a,a,i0,a,es15.8,a)') 'starcrash.x: stopped by ', trim(signame), &
             ' at NIT=', nit, ', T=', t, &
             ': restart.sph written; run starcrash.x again in this folder to continue'
        flush(error_unit)
      end if
      call release_run_lock()
      call MPI_Finalize(ierr)
      stop 128 + sig(1), quiet=.true.
    end if
  end do
  call driver_finish()
  call release_run_lock()
  call MPI_Finalize(ierr)

contains

  subroutine fail(msg)
    character(len=*), intent(in) :: msg
    integer :: ie
    if (rank == 0) write(error_unit, '(a)') 'starcrash.x: error: '//trim(msg)
    call MPI_Finalize(ie)
    stop 2, quiet=.true.
  end subroutine fail
end program starcrash_main
