! kernel_wendland.inc: the Wendland (1995) C6 and C4 kernels in 3D (Dehnen & Aly 2012, Table 1),
! support 2h like the cubic spline (so the neighbour lists, NNOPT and ADJUST are unchanged),
! as functions of u^2 = r^2/h^2 with q = u/2 = r/(2h):
!   C6: W = 1365/(512 pi) (1-q)^8 (1 + 8q + 25q^2 + 32q^3),  W'(u)/u = -(11/2) 1365/(512 pi) (1-q)^7 (1 + 7q + 16q^2)
!   C4: W =  495/(256 pi) (1-q)^6 (1 + 6q + 35q^2/3),        W'(u)/u = -(14/3)  495/(256 pi) (1-q)^5 (1 + 5q)
! (W in units of h^-3, W'/u of h^-5). INCLUDEd, as kernel_spline.inc, into the modules with pair
! loops so that it is inlined there; NKERNEL (StarSmasher's numbering) picks 1 = C6, 2 = C4.
! Branch-free: max(0, 1 - q) is zero beyond the support.

  !> Wendland C6 W(u) for u^2 = r^2/h^2 (zero for u >= 2).
  elemental real(dp) function wkern_c6(u2)
    real(dp), intent(in) :: u2
    real(dp) :: q, t, t2
    q = 0.5_dp * sqrt(u2)
    t = max(0.0_dp, 1.0_dp - q)
    t2 = t * t
    wkern_c6 = (1365.0_dp / (512.0_dp * pi)) * (t2 * t2) * (t2 * t2) * &
         (1.0_dp + q * (8.0_dp + q * (25.0_dp + 32.0_dp * q)))
  end function wkern_c6

  !> Wendland C6 W'(u)/u for u^2 = r^2/h^2 (finite at u = 0, zero for u >= 2).
  elemental real(dp) function dwkern_c6(u2)
    real(dp), intent(in) :: u2
    real(dp) :: q, t, t2
    q = 0.5_dp * sqrt(u2)
    t = max(0.0_dp, 1.0_dp - q)
    t2 = t * t
    dwkern_c6 = (-5.5_dp * 1365.0_dp / (512.0_dp * pi)) * (t2 * t2) * (t2 * t) * &
         (1.0_dp + q * (7.0_dp + 16.0_dp * q))
  end function dwkern_c6

  !> Wendland C4 W(u) for u^2 = r^2/h^2 (zero for u >= 2).
  elemental real(dp) function wkern_c4(u2)
    real(dp), intent(in) :: u2
    real(dp) :: q, t, t2
    q = 0.5_dp * sqrt(u2)
    t = max(0.0_dp, 1.0_dp - q)
    t2 = t * t
    wkern_c4 = (495.0_dp / (256.0_dp * pi)) * (t2 * t2 * t2) * &
         (1.0_dp + q * (6.0_dp + q * (35.0_dp / 3.0_dp)))
  end function wkern_c4

  !> Wendland C4 W'(u)/u for u^2 = r^2/h^2 (finite at u = 0, zero for u >= 2).
  elemental real(dp) function dwkern_c4(u2)
    real(dp), intent(in) :: u2
    real(dp) :: q, t, t2
    q = 0.5_dp * sqrt(u2)
    t = max(0.0_dp, 1.0_dp - q)
    t2 = t * t
    dwkern_c4 = (-(14.0_dp / 3.0_dp) * 495.0_dp / (256.0_dp * pi)) * (t2 * t2 * t) * &
         (1.0_dp + 5.0_dp * q)
  end function dwkern_c4
