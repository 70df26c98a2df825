!> starcrash.x: the legacy command-line program. Run in a folder holding
!> sph.input and sph.init (a new run) or sph.input and restart.sph (a restart),
!> it behaves like the StarCrash 1.0 executable (spec §8.7, §9.13).
!> Bad input stops every rank with a one-line message and exit code 2, before
!> any file is written.
program starcrash_main
  use mpi
  use params, only: read_input_namelist, read_init_namelist, check_input, iname
  use driver, only: driver_start, driver_step, driver_finish
  implicit none
  integer :: ierr, ios
  character(len=512) :: errmsg
  logical :: restart, done

  call MPI_Init(ierr)
  call read_input_namelist('sph.input', ios, errmsg)
  if (ios /= 0) call fail(errmsg)
  inquire(file='restart.sph', exist=restart)
  call check_input('sph.input', .not. restart, ios, errmsg)
  if (ios /= 0) call fail(errmsg)
  if (restart) then
    call driver_start(MPI_COMM_WORLD, '   ', 'restart.sph', ios, errmsg)
  else
    call read_init_namelist('sph.init', ios, errmsg)
    if (ios /= 0) call fail(errmsg)
    call driver_start(MPI_COMM_WORLD, iname, '', ios, errmsg)
  end if
  if (ios /= 0) call fail(errmsg)
  done = .false.
  do while (.not. done)
    call driver_step(done)
  end do
  call driver_finish()
  call MPI_Finalize(ierr)

contains

  subroutine fail(msg)
    use, intrinsic :: iso_fortran_env, only: error_unit
    character(len=*), intent(in) :: msg
    integer :: rank, ie
    call MPI_Comm_rank(MPI_COMM_WORLD, rank, ie)
    ! every rank reaches the same decision; only rank 0 speaks
    if (rank == 0) write(error_unit, '(a)') 'starcrash.x: error: '//trim(msg)
    call MPI_Finalize(ie)
    stop 2, quiet=.true.
  end subroutine fail
end program starcrash_main
