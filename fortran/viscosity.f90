!> viscosity: the velocity-field estimates used by the artificial viscosities,
!> CALCDIVV and GETCURLV (spec §5.1, §5.2), and the per-particle factors of the
!> three AV schemes (spec §5.3-5.5):
!>   div v_i  = (1/rho_i) sum_j m_j (v_j - v_i) . grad_i Wbar_ij
!>   curl v_i = (1/rho_i) sum_j m_j (v_i - v_j) x grad_i Wbar_ij   (only |curl v| is kept)
!>   Balsara (1995) switch f_i = |div v| / (|div v| + |curl v| + 1e-5 c_i/h_i)
!>   Hernquist & Katz (1989) q_i = alpha h rho c |div v| + beta h^2 rho (div v)^2 for div v < 0
!> Run-time parameters: GAM, ALPHA, BETA, NKERNEL (module params).
module viscosity
  use kinds, only: dp, pi
  use params, only: gam, alpha, beta, nkernel
  use state, only: npart, x, y, z, vx, vy, vz, am, hp, a, rho, divv, curlv
  use parallel, only: n_lower, n_upper, sum_reduce
  use neighbours, only: nbr_start, nbr_end, nbr_list, longest_list
  implicit none
  private
  public :: calcdivv, sound_speed, balsara_factor, hk_pressure

  real(dp), allocatable :: work(:)
  real(dp), allocatable :: bdw(:)   !< kernel gradients of one owner's list

contains

  !> CALCDIVV and GETCURLV in one pass over the lists: DIVV and |curl v| (CURLV).
  subroutine calcdivv()
    integer :: i, ii, n, nlist
    n = npart
    if (allocated(work)) then
      if (size(work) /= 4 * n) deallocate(work)
    end if
    if (.not. allocated(work)) allocate(work(4 * n))
    nlist = longest_list()
    if (allocated(bdw)) then
      if (size(bdw) < nlist) deallocate(bdw)
    end if
    if (.not. allocated(bdw)) allocate(bdw(nlist))
    work = 0
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      call owner_divv(i, nbr_start(ii), nbr_end(ii), nbr_list, n, x, y, z, vx, vy, vz, am, hp, &
           bdw, work)
    end do
    call sum_reduce(work)
    divv(1:n) = work(1:n) / rho(1:n)
    curlv(1:n) = sqrt(work(n+1:2*n)**2 + work(2*n+1:3*n)**2 + work(3*n+1:4*n)**2) / rho(1:n)
  end subroutine calcdivv

  !> The div v and curl v sums of owner i's list (entries k1..k2 of list) into work
  !> (-sum m v_ij . grad W at work(i), the curl components at work(n+i), work(2n+i),
  !> work(3n+i), and the reactions at j). Kernel gradients first (a loop the compiler
  !> vectorises), then the sums; the arrays are dummy arguments so that the loops run in
  !> registers (module arrays are re-read through their descriptors after every store).
  subroutine owner_divv(i, k1, k2, list, n, px, py, pz, pvx, pvy, pvz, pm, ph, bw, work)
    integer, intent(in) :: i, k1, k2, list(*), n
    real(dp), intent(in) :: px(*), py(*), pz(*), pvx(*), pvy(*), pvz(*), pm(*), ph(*)
    real(dp), intent(inout) :: bw(*), work(*)
    integer :: k, j
    real(dp) :: hi2inv, hi5inv, dx, dy, dz, dvx, dvy, dvz, dij, tij, kx, ky, kz, halfmi, halfmj
    hi2inv = 1.0_dp / (ph(i) * ph(i))
    hi5inv = hi2inv * hi2inv / ph(i)
    halfmi = 0.5_dp * pm(i)
    do k = 1, k2 - k1 + 1
      j = list(k1 + k - 1)
      dx = px(i) - px(j); dy = py(i) - py(j); dz = pz(i) - pz(j)
      bw(k) = dx*dx + dy*dy + dz*dz
    end do
    call kernel_dw_block(nkernel, k2 - k1 + 1, hi2inv, hi5inv, bw)
    do k = 1, k2 - k1 + 1
      j = list(k1 + k - 1)
      if (j == i) cycle
      dx = px(i) - px(j); dy = py(i) - py(j); dz = pz(i) - pz(j)
      dvx = pvx(i) - pvx(j); dvy = pvy(i) - pvy(j); dvz = pvz(i) - pvz(j)
      dij = bw(k)
      tij = dij * (dx*dvx + dy*dvy + dz*dvz)
      ! v_ij x r_ij
      kx = dz*dvy - dy*dvz
      ky = dx*dvz - dz*dvx
      kz = dy*dvx - dx*dvy
      halfmj = 0.5_dp * pm(j)
      work(i) = work(i) - halfmj * tij
      work(j) = work(j) - halfmi * tij
      work(n + i) = work(n + i) + halfmj * dij * kx
      work(n + j) = work(n + j) + halfmi * dij * kx
      work(2*n + i) = work(2*n + i) + halfmj * dij * ky
      work(2*n + j) = work(2*n + j) + halfmi * dij * ky
      work(3*n + i) = work(3*n + i) + halfmj * dij * kz
      work(3*n + j) = work(3*n + j) + halfmi * dij * kz
    end do
  end subroutine owner_divv

  !> Adiabatic sound speed c = sqrt(GAM A rho^(GAM-1)).
  elemental real(dp) function sound_speed(ai, rhoi)
    real(dp), intent(in) :: ai, rhoi
    if (gam == 2.0_dp) then
      sound_speed = sqrt(gam * ai * rhoi)   ! rho^1 = rho exactly: the same bits, no pow
    else
      sound_speed = sqrt(gam * ai * rhoi**(gam - 1.0_dp))
    end if
  end function sound_speed

  !> Balsara's switch f_i (spec §5.3); 0 where the velocity field is locally uniform and
  !> the gas has no pressure (the formula would give 0/0).
  elemental real(dp) function balsara_factor(dv, cv, ci, hi)
    real(dp), intent(in) :: dv, cv, ci, hi
    real(dp) :: den
    den = abs(dv) + abs(cv) + 1.0e-5_dp * ci / hi
    if (den > 0) then
      balsara_factor = abs(dv) / den
    else
      balsara_factor = 0
    end if
  end function balsara_factor

  !> Hernquist-Katz q_i (spec §5.5): zero for an expanding particle.
  elemental real(dp) function hk_pressure(dv, ci, hi, rhoi)
    real(dp), intent(in) :: dv, ci, hi, rhoi
    if (dv < 0) then
      hk_pressure = alpha * hi * rhoi * ci * abs(dv) + beta * hi * hi * rhoi * dv * dv
    else
      hk_pressure = 0
    end if
  end function hk_pressure

  include 'kernel_spline.inc'
  include 'kernel_wendland.inc'
  include 'kernel_blocks.inc'

end module viscosity
