!> density: RHOS, the SPH density by gather-scatter over the neighbour lists (spec §4).
!>
!>   rho_i = sum_j m_j (W(r_ij, h_i) + W(r_ij, h_j)) / 2,   self term m_i W(0, h_i)
!>
!> computed as in the original: each owner i adds m_j W_ij(h_i)/2 to itself and
!> m_i W_ij(h_i)/2 to j (j in L(i) exactly when r_ij < 2 h_i), then the partial
!> sums are all-reduced. Then rho = max(rho, RHOTINY) and POR2 = A rho^(GAM-2).
module density
  use kinds, only: dp, pi
  use params, only: gam, rhotiny
  use state, only: npart, x, y, z, am, hp, a, rho, por2
  use parallel, only: n_lower, n_upper, sum_reduce
  use neighbours, only: nbr_start, nbr_end, nbr_list, longest_list
  implicit none
  private
  public :: rhos

  real(dp), allocatable :: wbuf(:)   !< kernel values of one owner's list

contains

  subroutine rhos()
    integer :: i, ii
    call ensure_buffer()
    rho(1:npart) = 0
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      call owner_density(i, nbr_start(ii), nbr_end(ii), nbr_list, x, y, z, am, hp, wbuf, rho)
    end do
    call sum_reduce(rho(1:npart))
    rho(1:npart) = max(rho(1:npart), rhotiny)
    if (gam == 2.0_dp) then
      ! rho^0 = 1 exactly: the same bits without N calls of pow (the n = 1 polytropes)
      por2(1:npart) = a(1:npart)
    else
      por2(1:npart) = a(1:npart) * rho(1:npart)**(gam - 2.0_dp)
    end if
  end subroutine rhos

  !> The contributions of owner i's list (entries k1..k2 of list): m_j W_ij(h_i)/2 to
  !> rho_i, m_i W_ij(h_i)/2 to rho_j. Two passes: the kernel values first (a loop without
  !> stores to shared arrays, which the compiler vectorises), then the gather-scatter
  !> sums. The arrays are dummy arguments, so that the loops run in registers (the
  !> module's arrays are re-read through their descriptors after every store).
  subroutine owner_density(i, k1, k2, list, px, py, pz, pm, ph, w, dens)
    integer, intent(in) :: i, k1, k2, list(*)
    real(dp), intent(in) :: px(*), py(*), pz(*), pm(*), ph(*)
    real(dp), intent(inout) :: w(*), dens(*)
    integer :: j, k
    real(dp) :: hi2inv, hi3inv, dx, dy, dz, xi, yi, zi, rhoi, halfmi
    hi2inv = 1.0_dp / (ph(i) * ph(i))
    hi3inv = hi2inv / ph(i)
    halfmi = 0.5_dp * pm(i)
    xi = px(i); yi = py(i); zi = pz(i)
    do k = 1, k2 - k1 + 1
      j = list(k1 + k - 1)
      dx = xi - px(j); dy = yi - py(j); dz = zi - pz(j)
      w(k) = wkern((dx*dx + dy*dy + dz*dz) * hi2inv) * hi3inv
    end do
    rhoi = 0
    do k = 1, k2 - k1 + 1
      j = list(k1 + k - 1)
      rhoi = rhoi + 0.5_dp * pm(j) * w(k)
      dens(j) = dens(j) + halfmi * w(k)
    end do
    dens(i) = dens(i) + rhoi
  end subroutine owner_density

  !> wbuf large enough for the longest list of this rank.
  subroutine ensure_buffer()
    integer :: need
    need = longest_list()
    if (allocated(wbuf)) then
      if (size(wbuf) >= need) return
      deallocate(wbuf)
    end if
    allocate(wbuf(need))
  end subroutine ensure_buffer

  include 'kernel_spline.inc'

end module density
