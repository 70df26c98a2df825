!> kernel: the cubic-spline SPH kernel of Rasio & Shapiro (1992), support 2h (spec §2).
!>
!>   W(u)  = (1/pi) { 1 - 3/2 u^2 + 3/4 u^3   (0 <= u < 1)
!>                  { 1/4 (2-u)^3             (1 <= u < 2),   0 beyond
!>   DW(u) = W'(u)/u, so that grad_i W(r_ij, h) = DW(u) r_ij / h^5.
!>
!> The pair loops evaluate W and DW analytically (wkern, dwkern, from u^2 = r^2/h^2),
!> from kernel_spline.inc, which those modules include so that it is inlined there.
!> TABULINIT builds the original's NTAB-point tables in u^2 (spec §2, Appendix B4)
!> for users who want them; they are not used by the loops (README: differences).
module kernel
  use kinds, only: dp, pi
  implicit none
  private

  integer, parameter, public :: ntab = 100000
  real(dp), allocatable, public :: wtab(:), dwtab(:)
  real(dp), public :: ctab = 0

  public :: tabulinit, wkern, dwkern, w, dw

contains

  !> W(u) for u = r/h: the spline of kernel_spline.inc, the one the pair loops use
  !> (sqrt(u*u) = u exactly, so nothing is lost by going through u^2).
  elemental real(dp) function w(u)
    real(dp), intent(in) :: u
    w = wkern(u * u)
  end function w

  !> DW(u) = W'(u)/u for u = r/h (finite at u = 0: -3/pi), as w.
  elemental real(dp) function dw(u)
    real(dp), intent(in) :: u
    dw = dwkern(u * u)
  end function dw

  include 'kernel_spline.inc'

  !> TABULINIT: WTAB(t) = W(sqrt(s_t)), DWTAB(t) = DW(sqrt(s_t)), s_t = 4(t-1)/(NTAB-1) + 1e-15.
  subroutine tabulinit()
    integer :: it
    real(dp) :: s
    if (.not. allocated(wtab)) allocate(wtab(ntab), dwtab(ntab))
    ctab = real(ntab - 1, dp) / 4.0_dp
    do it = 1, ntab
      s = 4.0_dp * real(it - 1, dp) / real(ntab - 1, dp) + 1.0e-15_dp
      wtab(it) = w(sqrt(s))
      dwtab(it) = dw(sqrt(s))
    end do
  end subroutine tabulinit

end module kernel
