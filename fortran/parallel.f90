!> parallel: the MPI communicator, owner ranges (GRAVQUANT, spec §9.12) and reductions.
!>
!> Replicated data: every rank has all particles; rank r owns the contiguous
!> range n_lower..n_upper of stride (N-1)/nprocs+1 and loops over it; partial
!> sums over full-length arrays are then all-reduced. The communicator is given
!> by the caller (MPI_COMM_WORLD in starcrash.x, comm.py2f() from mpi4py).
module parallel
  use mpi
  use kinds, only: dp
  implicit none
  private

  integer, public :: comm = MPI_COMM_NULL
  integer, public :: myrank = 0
  integer, public :: nprocs = 1
  integer, public :: n_lower = 1, n_upper = 0

  public :: parallel_init, gravquant, sum_reduce, sum_reduce_int, max_reduce, abort_run, is_root

  interface sum_reduce
    module procedure sum_reduce_1d, sum_reduce_scalar
  end interface sum_reduce

contains

  !> Adopt the communicator `fcomm` (a Fortran handle).
  subroutine parallel_init(fcomm)
    integer, intent(in) :: fcomm
    integer :: ierr
    comm = fcomm
    call MPI_Comm_rank(comm, myrank, ierr)
    call MPI_Comm_size(comm, nprocs, ierr)
  end subroutine parallel_init

  logical function is_root()
    is_root = (myrank == 0)
  end function is_root

  !> GRAVQUANT: owner range of this rank for n particles (spec §9.12).
  !> The gravity slabs are owned by gravity_fft (FFTW's own decomposition).
  subroutine gravquant(n)
    integer, intent(in) :: n
    integer :: stride
    stride = (n - 1) / nprocs + 1
    n_lower = stride * myrank + 1
    n_upper = min(n_lower + stride - 1, n)
  end subroutine gravquant

  subroutine sum_reduce_1d(arr)
    real(dp), intent(inout) :: arr(:)
    integer :: ierr
    if (nprocs > 1) call MPI_Allreduce(MPI_IN_PLACE, arr, size(arr), MPI_DOUBLE_PRECISION, &
         MPI_SUM, comm, ierr)
  end subroutine sum_reduce_1d

  subroutine sum_reduce_scalar(val)
    real(dp), intent(inout) :: val
    integer :: ierr
    if (nprocs > 1) call MPI_Allreduce(MPI_IN_PLACE, val, 1, MPI_DOUBLE_PRECISION, &
         MPI_SUM, comm, ierr)
  end subroutine sum_reduce_scalar

  subroutine sum_reduce_int(arr)
    integer, intent(inout) :: arr(:)
    integer :: ierr
    if (nprocs > 1) call MPI_Allreduce(MPI_IN_PLACE, arr, size(arr), MPI_INTEGER, &
         MPI_SUM, comm, ierr)
  end subroutine sum_reduce_int

  subroutine max_reduce(arr)
    real(dp), intent(inout) :: arr(:)
    integer :: ierr
    if (nprocs > 1) call MPI_Allreduce(MPI_IN_PLACE, arr, size(arr), MPI_DOUBLE_PRECISION, &
         MPI_MAX, comm, ierr)
  end subroutine max_reduce

  !> Print a one-line error (rank 0) and end every rank with exit code `code`.
  subroutine abort_run(msg, code)
    use, intrinsic :: iso_fortran_env, only: error_unit
    character(len=*), intent(in) :: msg
    integer, intent(in) :: code
    integer :: ierr
    write(error_unit, '(a)') 'starcrash: error: '//trim(msg)
    flush(error_unit)
    if (nprocs > 1) then
      call MPI_Abort(comm, code, ierr)
    end if
    error stop code, quiet=.true.
  end subroutine abort_run

end module parallel
