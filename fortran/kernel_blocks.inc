! kernel_blocks.inc: the kernel of the run (NKERNEL: 0 cubic spline, 1 Wendland C6, 2 Wendland
! C4) over one owner's list, chosen once per list: the select stands outside the loops, each
! loop calls one inlined kernel (kernel_spline.inc, kernel_wendland.inc, INCLUDEd beside this
! file) and vectorises. The cubic-spline loops compute exactly what the pair loops computed
! before NKERNEL existed (the same expressions: the same bits).

  !> w(k) = W(u_k)/h^3 with u_k^2 = r2(k) h2inv, k = 1..m.
  pure subroutine kernel_w_block(nk, m, r2, h2inv, h3inv, w)
    integer, intent(in) :: nk, m
    real(dp), intent(in) :: r2(*), h2inv, h3inv
    real(dp), intent(out) :: w(*)
    integer :: k
    select case (nk)
    case (1)
      do k = 1, m
        w(k) = wkern_c6(r2(k) * h2inv) * h3inv
      end do
    case (2)
      do k = 1, m
        w(k) = wkern_c4(r2(k) * h2inv) * h3inv
      end do
    case default
      do k = 1, m
        w(k) = wkern(r2(k) * h2inv) * h3inv
      end do
    end select
  end subroutine kernel_w_block

  !> In place: b(k) = r_k^2 on entry, D_k = (W'(u_k)/u_k)/h^5 on exit, u_k^2 = r_k^2 h2inv.
  pure subroutine kernel_dw_block(nk, m, h2inv, h5inv, b)
    integer, intent(in) :: nk, m
    real(dp), intent(in) :: h2inv, h5inv
    real(dp), intent(inout) :: b(*)
    integer :: k
    select case (nk)
    case (1)
      do k = 1, m
        b(k) = dwkern_c6(b(k) * h2inv) * h5inv
      end do
    case (2)
      do k = 1, m
        b(k) = dwkern_c4(b(k) * h2inv) * h5inv
      end do
    case default
      do k = 1, m
        b(k) = dwkern(b(k) * h2inv) * h5inv
      end do
    end select
  end subroutine kernel_dw_block

  !> The h-density solve of module gradh, one pass: w(k) = W(u_k) and g(k) = 3 W(u_k) +
  !> u_k W'(u_k), dimensionless (so W(r, h) = w/h^3 and dW/dh = -g/h^4), u_k^2 = r2(k) h2inv.
  !> Both kernel functions of the same u_k in one loop: the square root is computed once.
  pure subroutine kernel_w_g_block(nk, m, r2, h2inv, w, g)
    integer, intent(in) :: nk, m
    real(dp), intent(in) :: r2(*), h2inv
    real(dp), intent(out) :: w(*), g(*)
    integer :: k
    real(dp) :: u2, u, inner, outer
    select case (nk)
    case (1)
      do k = 1, m
        u2 = r2(k) * h2inv
        w(k) = wkern_c6(u2)
        g(k) = 3.0_dp * w(k) + u2 * dwkern_c6(u2)
      end do
    case (2)
      do k = 1, m
        u2 = r2(k) * h2inv
        w(k) = wkern_c4(u2)
        g(k) = 3.0_dp * w(k) + u2 * dwkern_c4(u2)
      end do
    case default
      ! the spline's pieces of kernel_spline.inc once: W = ((2-u)^3/4 - (1-u)^3 [u < 1])/pi,
      ! u W'(u) = u (-3 (2-u)^2/4 + 3 (1-u)^2 [u < 1])/pi
      do k = 1, m
        u = sqrt(r2(k) * h2inv)
        outer = max(0.0_dp, 2.0_dp - u)
        inner = max(0.0_dp, 1.0_dp - u)
        w(k) = (0.25_dp * outer**3 - inner**3) * (1.0_dp / pi)
        g(k) = 3.0_dp * w(k) + u * (3.0_dp * inner * inner - 0.75_dp * outer * outer) * &
             (1.0_dp / pi)
      end do
    end select
  end subroutine kernel_w_g_block
