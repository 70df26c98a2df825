! kernel_spline.inc: the cubic spline of module kernel (spec §2) as functions of
! u^2 = r^2/h^2, written once and INCLUDEd into module kernel and into the modules
! with pair loops (density, forces, viscosity), where it is private.  Why: a call
! to a function of another module cannot be inlined (the core is built -fPIC for
! the Python extension, and without LTO gfortran never inlines across files); the
! out-of-line kernel calls were a quarter of the time of an iteration.
! The forms are branch-free where that is exact:
!   pi W(u)      = (2-u)^3/4 - (1-u)^3 [u < 1],       0 <= u < 2
!   pi W'(u)/u   = -3 + 9u/4  (u < 1),   -3 (2-u)^2 / (4u)  (1 <= u < 2)

  !> W(u) for u^2 = r^2/h^2 (zero for u >= 2).
  elemental real(dp) function wkern(u2)
    real(dp), intent(in) :: u2
    real(dp) :: u
    u = sqrt(u2)
    wkern = (0.25_dp * max(0.0_dp, 2.0_dp - u)**3 - max(0.0_dp, 1.0_dp - u)**3) * &
         (1.0_dp / pi)
  end function wkern

  !> DW(u) = W'(u)/u for u^2 = r^2/h^2 (-3/pi at u = 0, zero for u >= 2).
  elemental real(dp) function dwkern(u2)
    real(dp), intent(in) :: u2
    real(dp) :: u, inner, outer
    u = sqrt(u2)
    ! both pieces computed, then selected (a select vectorises, a branch does not); the
    ! outer piece divides by max(u, 1), which is u wherever it is selected
    inner = -3.0_dp + 2.25_dp * u
    outer = -0.75_dp * max(0.0_dp, 2.0_dp - u)**2 / max(u, 1.0_dp)
    dwkern = merge(inner, outer, u < 1.0_dp) * (1.0_dp / pi)
  end function dwkern
