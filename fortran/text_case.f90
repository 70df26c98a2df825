!> text_case: the small text helpers of the input checks (params.check_input and
!> input_reader), which name variables in upper case and integers without blanks in their
!> one-line messages: upper, lower (ASCII letters only) and istr (an integer as '(i0)').
!> Run-time parameters: none.
module text_case
  implicit none
  private
  public :: upper, lower, istr

contains

  !> s with a-z turned into A-Z.
  pure function upper(s) result(u)
    character(len=*), intent(in) :: s
    character(len=len(s)) :: u
    integer :: k, ic
    u = s
    do k = 1, len(s)
      ic = iachar(s(k:k))
      if (ic >= iachar('a') .and. ic <= iachar('z')) u(k:k) = achar(ic - 32)
    end do
  end function upper

  !> s with A-Z turned into a-z.
  pure function lower(s) result(l)
    character(len=*), intent(in) :: s
    character(len=len(s)) :: l
    integer :: k, ic
    l = s
    do k = 1, len(s)
      ic = iachar(s(k:k))
      if (ic >= iachar('A') .and. ic <= iachar('Z')) l(k:k) = achar(ic + 32)
    end do
  end function lower

  !> i as the shortest decimal text ('(i0)').
  pure function istr(i) result(t)
    integer, intent(in) :: i
    character(len=:), allocatable :: t
    character(len=16) :: buf
    write(buf, '(i0)') i
    t = trim(buf)
  end function istr

end module text_case
