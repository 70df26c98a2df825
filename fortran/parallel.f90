!> parallel: the MPI communicator, owner ranges (GRAVQUANT, spec §9.12) and reductions.
!>
!> Replicated data: every rank has all particles; rank r owns the contiguous
!> range n_lower..n_upper of stride (N-1)/nprocs+1 and loops over it; partial
!> sums over full-length arrays are then all-reduced. The communicator is given
!> by the caller (MPI_COMM_WORLD in starcrash.x, comm.py2f() from mpi4py).
!>
!> Because every rank holds all N particles, the memory a run needs is per rank;
!> mem_available_bytes and run_memory_bytes give the guard of the input checks
!> (README "Differences": a particle count that cannot fit is refused up front).
!> stop_run is the clean collective stop for run-time failures (NaN, NNMAX guard):
!> every rank calls it with the same decision, rank 0 prints one line, MPI is
!> finalised and the process ends with the given exit code.
!> The reductions are timed as communication (module timing, ph_comm; nothing on 1 rank).
module parallel
  use mpi
  use, intrinsic :: iso_fortran_env, only: int64
  use kinds, only: dp
  use timing, only: timer_push, timer_pop, ph_comm
  use threads, only: threads_init
  implicit none
  private

  integer, public :: comm = MPI_COMM_NULL
  integer, public :: myrank = 0
  integer, public :: nprocs = 1
  integer, public :: n_lower = 1, n_upper = 0

  public :: parallel_init, gravquant, sum_reduce, sum_reduce_int, max_reduce, abort_run, is_root
  public :: max_reduce_int, stop_run, mem_available_bytes, run_memory_bytes, format_gbytes
  public :: repr_real

  !> Lower bounds of the memory a run needs on each rank (measured with gfortran 12:
  !> ~350 B per particle plus ~4 B per neighbour-list entry, and ~7 B per cell of the
  !> (2 NGRAV)^3 FFT grid on one rank, ~6 B on two: the pruned FFT of gravity_fft stores only
  !> NGRAV+1 planes, 4 B per cell over the ranks, plus ~2 B of replicated Green's octant and
  !> potential). Lower bounds, so that only runs that surely cannot fit are refused.
  integer(int64), parameter :: bytes_per_particle = 300
  integer(int64), parameter :: bytes_per_neighbour = 4
  integer(int64), parameter :: bytes_per_fft_cell = 4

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
    call threads_init()
  end subroutine parallel_init

  logical function is_root()
    is_root = (myrank == 0)
  end function is_root

  !> GRAVQUANT: owner range of this rank for n particles (spec §9.12).
  !> The gravity slabs are owned by gravity_fft (its own z- and ky-slab decomposition).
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
    if (nprocs <= 1) return
    call timer_push(ph_comm)
    call MPI_Allreduce(MPI_IN_PLACE, arr, size(arr), MPI_DOUBLE_PRECISION, MPI_SUM, comm, ierr)
    call timer_pop()
  end subroutine sum_reduce_1d

  subroutine sum_reduce_scalar(val)
    real(dp), intent(inout) :: val
    integer :: ierr
    if (nprocs <= 1) return
    call timer_push(ph_comm)
    call MPI_Allreduce(MPI_IN_PLACE, val, 1, MPI_DOUBLE_PRECISION, MPI_SUM, comm, ierr)
    call timer_pop()
  end subroutine sum_reduce_scalar

  subroutine sum_reduce_int(arr)
    integer, intent(inout) :: arr(:)
    integer :: ierr
    if (nprocs <= 1) return
    call timer_push(ph_comm)
    call MPI_Allreduce(MPI_IN_PLACE, arr, size(arr), MPI_INTEGER, MPI_SUM, comm, ierr)
    call timer_pop()
  end subroutine sum_reduce_int

  subroutine max_reduce(arr)
    real(dp), intent(inout) :: arr(:)
    integer :: ierr
    if (nprocs <= 1) return
    call timer_push(ph_comm)
    call MPI_Allreduce(MPI_IN_PLACE, arr, size(arr), MPI_DOUBLE_PRECISION, MPI_MAX, comm, ierr)
    call timer_pop()
  end subroutine max_reduce

  !> Maximum of integers over the ranks (in place).
  subroutine max_reduce_int(arr)
    integer, intent(inout) :: arr(:)
    integer :: ierr
    if (nprocs <= 1) return
    call timer_push(ph_comm)
    call MPI_Allreduce(MPI_IN_PLACE, arr, size(arr), MPI_INTEGER, MPI_MAX, comm, ierr)
    call timer_pop()
  end subroutine max_reduce_int

  !> Collective clean stop: every rank calls it with the same decision. Rank 0 prints
  !> 'starcrash: error: <msg>' (one line), MPI is finalised and the process exits with
  !> `code`. Used where the failure is known on all ranks (after a reduction), so no
  !> MPI_Abort banner is needed.
  subroutine stop_run(msg, code)
    use, intrinsic :: iso_fortran_env, only: error_unit, output_unit
    character(len=*), intent(in) :: msg
    integer, intent(in) :: code
    integer :: ierr
    logical :: up, down
    flush(output_unit)
    if (myrank == 0) then
      write(error_unit, '(a)') 'starcrash: error: '//trim(msg)
      flush(error_unit)
    end if
    call MPI_Initialized(up, ierr)
    call MPI_Finalized(down, ierr)
    if (up .and. .not. down) then
      if (nprocs > 1) call MPI_Barrier(comm, ierr)
      call MPI_Finalize(ierr)
    end if
    ! STOP, not ERROR STOP: the decision is collective and MPI is finalised, and
    ! libgfortran would print a backtrace after ERROR STOP
    stop code, quiet=.true.
  end subroutine stop_run

  !> MemAvailable of /proc/meminfo in bytes, or -1 where it cannot be read.
  integer(int64) function mem_available_bytes() result(bytes)
    integer :: unit, ios, k
    character(len=256) :: line
    integer(int64) :: kb
    bytes = -1
    open(newunit=unit, file='/proc/meminfo', status='old', action='read', iostat=ios)
    if (ios /= 0) return
    do
      read(unit, '(a)', iostat=ios) line
      if (ios /= 0) exit
      if (line(1:13) == 'MemAvailable:') then
        k = index(line, 'kB')
        if (k == 0) k = len_trim(line) + 1
        read(line(14:k-1), *, iostat=ios) kb
        if (ios == 0) bytes = kb * 1024_int64
        exit
      end if
    end do
    close(unit)
  end function mem_available_bytes

  !> Lower bound of the bytes one rank needs for `np` particles with `nnopt`
  !> neighbours and, when `with_gravity`, the FFT grid of `ngrav` (spec §1.5, §6.2).
  pure integer(int64) function run_memory_bytes(np, nnopt, ngrav, with_gravity) result(bytes)
    integer(int64), intent(in) :: np
    integer, intent(in) :: nnopt, ngrav
    logical, intent(in) :: with_gravity
    bytes = np * (bytes_per_particle + bytes_per_neighbour * max(nnopt, 0))
    if (with_gravity) bytes = bytes + bytes_per_fft_cell * (2_int64 * max(ngrav, 0))**3
  end function run_memory_bytes

  !> Bytes as '12.3 GB' (decimal units), for messages; the Python side prints the same.
  function format_gbytes(b) result(s)
    integer(int64), intent(in) :: b
    character(len=:), allocatable :: s
    character(len=32) :: buf
    write(buf, '(f0.1,a)') real(b, dp) / 1.0e9_dp, ' GB'
    s = trim(buf)
    if (s(1:1) == '.') s = '0'//s
  end function format_gbytes

  !> A real as Python's repr() writes it (shortest digits that read back exactly;
  !> fixed notation for 1e-4 <= |x| < 1e16, else d.ddde+XX): '1.0', '0.01', '1e+30',
  !> 'nan', '-inf'. The input checks of starcrash.x and of the Python package
  !> (inputs.validate) then give byte-identical messages.
  function repr_real(x) result(s)
    use, intrinsic :: ieee_arithmetic, only: ieee_is_nan, ieee_is_finite
    real(dp), intent(in) :: x
    character(len=:), allocatable :: s
    character(len=40) :: buf, fmt
    character(len=20) :: digits
    real(dp) :: y
    integer :: d, e, ios, k, nd
    if (ieee_is_nan(x)) then
      s = 'nan'
      return
    end if
    if (.not. ieee_is_finite(x)) then
      s = 'inf'
      if (x < 0) s = '-inf'
      return
    end if
    if (x == 0) then
      s = '0.0'
      if (sign(1.0_dp, x) < 0) s = '-0.0'
      return
    end if
    ! shortest correctly rounded mantissa that reads back to x
    do d = 1, 17
      write(fmt, '(a,i0,a,i0,a)') '(es', d + 10, '.', d - 1, 'e3)'
      write(buf, fmt) abs(x)
      read(buf, *, iostat=ios) y
      if (ios == 0 .and. y == abs(x)) exit
    end do
    buf = adjustl(buf)
    k = index(buf, 'E')
    read(buf(k+1:), *) e
    digits = ''
    nd = 0
    do d = 1, k - 1
      if (buf(d:d) >= '0' .and. buf(d:d) <= '9') then
        nd = nd + 1
        digits(nd:nd) = buf(d:d)
      end if
    end do
    do while (nd > 1 .and. digits(nd:nd) == '0')
      nd = nd - 1
    end do
    if (e >= -4 .and. e < 16) then
      if (e >= 0) then
        if (nd <= e + 1) then
          s = digits(1:nd)//repeat('0', e + 1 - nd)//'.0'
        else
          s = digits(1:e+1)//'.'//digits(e+2:nd)
        end if
      else
        s = '0.'//repeat('0', -e - 1)//digits(1:nd)
      end if
    else
      s = digits(1:1)
      if (nd > 1) s = s//'.'//digits(2:nd)
      write(buf, '(i0.2)') abs(e)
      if (e < 0) then
        s = s//'e-'//trim(adjustl(buf))
      else
        s = s//'e+'//trim(adjustl(buf))
      end if
    end if
    if (x < 0) s = '-'//s
  end function repr_real

  !> Print a one-line error (rank 0) and end every rank with exit code `code`.
  subroutine abort_run(msg, code)
    use, intrinsic :: iso_fortran_env, only: error_unit
    character(len=*), intent(in) :: msg
    integer, intent(in) :: code
    integer :: ierr
    logical :: up, down
    write(error_unit, '(a)') 'starcrash: error: '//trim(msg)
    flush(error_unit)
    if (nprocs > 1) then
      call MPI_Abort(comm, code, ierr)
    end if
    call MPI_Initialized(up, ierr)
    call MPI_Finalized(down, ierr)
    if (up .and. .not. down) call MPI_Finalize(ierr)
    stop code, quiet=.true.
  end subroutine abort_run

end module parallel
