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
    integer :: i, ii, jj, j, k, nlist
    real(dp) :: hi2inv, hi3inv, dx, dy, dz, xi, yi, zi, rhoi, halfmi
    call ensure_buffer()
    rho(1:npart) = 0
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      hi2inv = 1.0_dp / (hp(i) * hp(i))
      hi3inv = hi2inv / hp(i)
      halfmi = 0.5_dp * am(i)
      xi = x(i); yi = y(i); zi = z(i)
      nlist = nbr_end(ii) - nbr_start(ii) + 1
      ! two passes: the kernel values first (a loop without stores to shared arrays,
      ! which the compiler vectorises), then the gather-scatter sums
      do k = 1, nlist
        j = nbr_list(nbr_start(ii) + k - 1)
        dx = xi - x(j); dy = yi - y(j); dz = zi - z(j)
        wbuf(k) = wkern((dx*dx + dy*dy + dz*dz) * hi2inv) * hi3inv
      end do
      rhoi = 0
      do k = 1, nlist
        jj = nbr_start(ii) + k - 1
        j = nbr_list(jj)
        rhoi = rhoi + 0.5_dp * am(j) * wbuf(k)
        rho(j) = rho(j) + halfmi * wbuf(k)
      end do
      rho(i) = rho(i) + rhoi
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
