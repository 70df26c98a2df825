!> buffers: the work arrays of the pair loops, sized on demand.
!> A buffer that must match a particle count (exact) is reallocated whenever it differs; one that
!> only needs room for the longest list is reallocated only when it is too small.
module buffers
  use kinds, only: dp
  implicit none
  private
  public :: sized_buffer

contains

  !> buf holds n entries (exact), or at least n.
  subroutine sized_buffer(buf, n, exact)
    real(dp), allocatable, intent(inout) :: buf(:)
    integer, intent(in) :: n
    logical, intent(in) :: exact
    if (allocated(buf)) then
      if (size(buf) == n .or. (size(buf) > n .and. .not. exact)) return
      deallocate(buf)
    end if
    allocate(buf(n))
  end subroutine sized_buffer

end module buffers
