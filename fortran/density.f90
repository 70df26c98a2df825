!> density: RHOS, the SPH density by gather-scatter over the neighbour lists (spec §4).
!>
!>   rho_i = sum_j m_j (W(r_ij, h_i) + W(r_ij, h_j)) / 2,   self term m_i W(0, h_i)
!>
!> computed as in the original: each owner i adds m_j W_ij(h_i)/2 to itself and
!> m_i W_ij(h_i)/2 to j (j in L(i) exactly when r_ij < 2 h_i), then the partial
!> sums are all-reduced. Then rho = max(rho, RHOTINY) and POR2 = A rho^(GAM-2).
module density
  use kinds, only: dp
  use params, only: gam, rhotiny
  use state, only: npart, x, y, z, am, hp, a, rho, por2
  use parallel, only: n_lower, n_upper, sum_reduce
  use neighbours, only: nbr_start, nbr_list
  use kernel, only: wkern
  implicit none
  private
  public :: rhos

contains

  subroutine rhos()
    integer :: i, ii, jj, j
    real(dp) :: hi2inv, hi3inv, dx, dy, dz, wij, rhoi, halfmi
    rho(1:npart) = 0
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      hi2inv = 1.0_dp / (hp(i) * hp(i))
      hi3inv = hi2inv / hp(i)
      halfmi = 0.5_dp * am(i)
      rhoi = 0
      do jj = nbr_start(ii), nbr_start(ii + 1) - 1
        j = nbr_list(jj)
        dx = x(i) - x(j); dy = y(i) - y(j); dz = z(i) - z(j)
        wij = wkern((dx*dx + dy*dy + dz*dz) * hi2inv) * hi3inv
        rhoi = rhoi + 0.5_dp * am(j) * wij
        rho(j) = rho(j) + halfmi * wij
      end do
      rho(i) = rho(i) + rhoi
    end do
    call sum_reduce(rho(1:npart))
    rho(1:npart) = max(rho(1:npart), rhotiny)
    por2(1:npart) = a(1:npart) * rho(1:npart)**(gam - 2.0_dp)
  end subroutine rhos

end module density
