!> kernel: the SPH kernels, support 2h: the cubic spline of Rasio & Shapiro (1992) (spec §2,
!> NKERNEL = 0, StarCrash's), and the Wendland (1995) C6 and C4 kernels (NKERNEL = 1, 2,
!> StarSmasher's numbering; Dehnen & Aly 2012), kernel_wendland.inc.
!>
!>   W(u)  = (1/pi) { 1 - 3/2 u^2 + 3/4 u^3   (0 <= u < 1)
!>                  { 1/4 (2-u)^3             (1 <= u < 2),   0 beyond
!>   DW(u) = W'(u)/u, so that grad_i W(r_ij, h) = DW(u) r_ij / h^5.
!>
!> The pair loops evaluate W and DW analytically from u^2 = r^2/h^2 (kernel_spline.inc,
!> kernel_wendland.inc), one owner's list at a time through kernel_blocks.inc, which picks
!> the run's kernel outside the loop; those modules include the three files so that the
!> kernels are inlined there. kernel_w / kernel_dw give any of them by NKERNEL (tests, sc_kernel).
!> Run-time parameter: NKERNEL (module params), read by the pair-loop modules.
!> TABULINIT builds the original's NTAB-point tables in u^2 (spec §2, Appendix B4)
!> for users who want them; they are not used by the loops (README: differences).
module kernel
  use kinds, only: dp, pi
  implicit none
  private

  integer, parameter, public :: ntab = 100000
  real(dp), allocatable, public :: wtab(:), dwtab(:)
  real(dp), public :: ctab = 0

  public :: tabulinit, wkern, dwkern, w, dw, kernel_w, kernel_dw, self_bias_fraction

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

  !> W(u) of NKERNEL = nk (0 cubic spline, 1 Wendland C6, 2 Wendland C4) for u = r/h,
  !> through the pair loops' own kernel_w_block (so that sc_kernel tests what they evaluate).
  elemental real(dp) function kernel_w(nk, u)
    integer, intent(in) :: nk
    real(dp), intent(in) :: u
    real(dp) :: w1(1)
    call kernel_w_block(nk, 1, [u * u], 1.0_dp, 1.0_dp, w1)
    kernel_w = w1(1)
  end function kernel_w

  !> W'(u)/u of NKERNEL = nk for u = r/h, through kernel_dw_block, as kernel_w.
  elemental real(dp) function kernel_dw(nk, u)
    integer, intent(in) :: nk
    real(dp), intent(in) :: u
    real(dp) :: b(1)
    b(1) = u * u
    call kernel_dw_block(nk, 1, 1.0_dp, 1.0_dp, b)
    kernel_dw = b(1)
  end function kernel_dw

  !> Dehnen & Aly (2012, eqs. 18-19): the Wendland kernels overestimate the density by a
  !> fraction of the self-contribution, rho = sum - eps m W(0, h), eps = eps100 (N_H/100)^-alpha
  !> with N_H the neighbours within the support (NNOPT here): C6 eps100 = 0.0116, alpha = 2.236;
  !> C4 0.01342, 1.579. Zero for the cubic spline (StarCrash's density is uncorrected).
  pure real(dp) function self_bias_fraction(nk, nh)
    integer, intent(in) :: nk, nh
    select case (nk)
    case (1)
      self_bias_fraction = 0.0116_dp * (real(nh, dp) / 100.0_dp)**(-2.236_dp)
    case (2)
      self_bias_fraction = 0.01342_dp * (real(nh, dp) / 100.0_dp)**(-1.579_dp)
    case default
      self_bias_fraction = 0
    end select
  end function self_bias_fraction

  include 'kernel_spline.inc'
  include 'kernel_wendland.inc'
  include 'kernel_blocks.inc'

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
