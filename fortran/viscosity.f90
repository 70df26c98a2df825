!> viscosity: the velocity-field estimates used by the artificial viscosities,
!> CALCDIVV and GETCURLV (spec §5.1, §5.2), and the per-particle factors of the
!> three AV schemes (spec §5.3-5.5):
!>   div v_i  = (1/rho_i) sum_j m_j (v_j - v_i) . grad_i Wbar_ij
!>   curl v_i = (1/rho_i) sum_j m_j (v_i - v_j) x grad_i Wbar_ij   (only |curl v| is kept)
!>   Balsara (1995) switch f_i = |div v| / (|div v| + |curl v| + 1e-5 c_i/h_i)
!>   Hernquist & Katz (1989) q_i = alpha h rho c |div v| + beta h^2 rho (div v)^2 for div v < 0
!> NAV = 4, the time-dependent viscosity of Cullen & Dehnen (2010, sect. 2.2-2.3) as in Phantom
!> (Price et al. 2018, sect. 2.2.9), per particle (state%alphaav), updated once per force
!> evaluation of a dynamical step at the new positions (switch_update):
!>   A_i = xi_i max(0, -d(div v_i)/dt),  d(div v)/dt = div a - G_ab G_ba (G_ab = d v_b/d x_a, the
!>   accelerations of the last force evaluation: Cullen & Dehnen's eq. 9; switch_gradients),
!>   G and grad a by the linearly exact estimate (Cullen & Dehnen sect. 2.3, Phantom's exact
!>   linear interpolation): the SPH sums times the inverse of the particles' own second moment,
!>   so that any linear flow gets its exact d(div v)/dt (0 in rigid rotation), also at a surface,
!>   xi_i = (div v)^2 / ((div v)^2 + |curl v|^2 + (1e-5 c_i/h_i)^2)   (shear limiter),
!>   alpha_loc = ALPHA h_i^2 A_i / (vsig_i^2 + h_i^2 A_i),
!>   alpha_i = alpha_loc where alpha_loc >= alpha_i, else alpha_i decays to alpha_loc on the
!>   time scale tau_i = h_i/(decay_sigma vsig_i) (integrated exactly over the step),
!>   vsig_i the largest sound speed among i and its neighbours (signal_speeds).
!> ALPHA is the maximum; the beta term scales with alpha_i/ALPHA (Cullen & Dehnen use
!> beta = 2 alpha), so both terms switch off in shear flows. A new run starts from alpha_i =
!> ALPHA; where the AV comes on after a relaxation (TRELOFF), or in a restart without alpha_i,
!> alpha_i starts at alpha_loc (switch_from_local); restart.aux keeps alpha_i (the
!> accelerations are in the dump), so 8-byte restarts stay bit-exact.
!> Run-time parameters: GAM, ALPHA, BETA, NKERNEL, NAV (module params).
module viscosity
  use kinds, only: dp, pi
  use params, only: alpha, beta, nkernel
  use state, only: npart, nit, x, y, z, vx, vy, vz, vxdot, vydot, vzdot, am, hp, a, rho, divv, &
       curlv, alphaav, ensure_alphaav
  use parallel, only: n_lower, n_upper, sum_reduce, max_reduce
  use neighbours, only: nbr_start, nbr_end, nbr_list, longest_list
  use buffers, only: sized_buffer
  use eos, only: sound_speeds
  implicit none
  private
  public :: calcdivv, balsara_factor, hk_pressure
  public :: switch_start, switch_resume, switch_from_local, switch_update, shear_limiter, &
       switch_gradients

  !> Cullen & Dehnen's decay: tau = h/(decay_sigma c) (their 2 l = 0.1; Phantom's 0.1)
  real(dp), parameter, public :: decay_sigma = 0.1_dp
  logical :: start_local = .false.        !< the next update starts alpha_i at alpha_loc
  real(dp), allocatable :: vsig(:)        !< the switch's signal speeds (signal_speeds)
  integer, parameter :: ngsum = 24        !< the sums per particle of switch_gradients
  real(dp), allocatable :: gwork(:)       !< the sums of switch_gradients (ngsum N)
  real(dp), allocatable, public :: ddivv(:) !< d(div v)/dt along the flow (switch_gradients)

  real(dp), allocatable :: work(:)
  real(dp), allocatable :: bdw(:)   !< kernel gradients of one owner's list

contains

  !> CALCDIVV and GETCURLV in one pass over the lists: DIVV and |curl v| (CURLV).
  subroutine calcdivv()
    integer :: i, ii, n
    n = npart
    call sized_buffer(work, 4 * n, exact=.true.)
    call sized_buffer(bdw, longest_list(), exact=.false.)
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

  !> A new run (LFSTART): alpha_i = ALPHA (its first flow is unknown: a blast or a shock tube
  !> starts with its discontinuity).
  subroutine switch_start()
    call ensure_alphaav(alpha)
    alphaav(1:npart) = alpha
    start_local = .false.
  end subroutine switch_start

  !> A restart: alpha_i came from restart.aux (found). Else a dump of iteration 0 (the first
  !> state of a new run, e.g. written by LFSTART for `starcrash.initial.write_run`) starts
  !> from alpha_i = ALPHA as a new run does, and a later one from the switch's own alpha_loc
  !> at its first update (switch_from_local; not bit-exact then).
  subroutine switch_resume(found)
    logical, intent(in) :: found
    call ensure_alphaav(alpha)
    if (.not. found) then
      alphaav(1:npart) = alpha
      start_local = (nit > 0)
    end if
  end subroutine switch_resume

  !> Where the AV comes on only now, after a relaxation (TRELOFF) or in a restart that has no
  !> alpha_i: the next switch_update sets alpha_i = alpha_loc instead of keeping the larger of
  !> the two. A relaxed star or binary is in equilibrium and needs no viscosity; alpha_i = ALPHA
  !> would heat it for the decay time h/(0.1 vsig), tens of time units in a cool envelope.
  subroutine switch_from_local()
    start_local = .true.
  end subroutine switch_from_local

  !> After switch_gradients at the end of a step of length dtstep: the new alpha_i (module
  !> header); dtstep = 0 (LFSTART) changes nothing.
  subroutine switch_update(dtstep)
    real(dp), intent(in) :: dtstep
    integer :: i
    real(dp) :: vs, hi, growth, aloc, xi
    call ensure_alphaav(alpha)
    if (dtstep <= 0) return
    call signal_speeds()
    do i = 1, npart
      vs = vsig(i)
      hi = hp(i)
      xi = shear_limiter(divv(i), curlv(i), vs, hi)
      growth = hi * hi * xi * max(0.0_dp, -ddivv(i))
      if (growth > 0) then
        aloc = alpha * growth / (vs * vs + growth)
      else
        aloc = 0
      end if
      if (start_local .or. aloc >= alphaav(i)) then
        alphaav(i) = aloc
      else if (vs > 0) then
        alphaav(i) = aloc + (alphaav(i) - aloc) * exp(-decay_sigma * vs * dtstep / hi)
      end if
    end do
    start_local = .false.
  end subroutine switch_update

  !> vsig_i = the largest sound speed among particle i and its neighbours (both ways of every
  !> list, then a max over the ranks): Cullen & Dehnen's signal speed of the switch (their eq.
  !> 13 takes the neighbours' maximum), which does not vanish at a cold surface next to warm gas.
  subroutine signal_speeds()
    integer :: i, ii, k, j
    call sized_buffer(vsig, npart, exact=.true.)
    call sound_speeds(npart, a, rho, vsig)
    call sized_buffer(work, 4 * npart, exact=.true.)
    work(1:npart) = vsig(1:npart)
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      do k = nbr_start(ii), nbr_end(ii)
        j = nbr_list(k)
        work(i) = max(work(i), vsig(j))
        work(j) = max(work(j), vsig(i))
      end do
    end do
    vsig(1:npart) = work(1:npart)
    call max_reduce(vsig(1:npart))
  end subroutine signal_speeds

  !> Cullen & Dehnen's limiter in Balsara's form: 1 in pure compression, 0 in pure shear or
  !> rotation; 0 where the velocity field is uniform and the gas has no pressure.
  elemental real(dp) function shear_limiter(dv, cv, ci, hi)
    real(dp), intent(in) :: dv, cv, ci, hi
    real(dp) :: den
    den = dv * dv + cv * cv + (1.0e-5_dp * ci / hi)**2
    if (den > 0) then
      shear_limiter = dv * dv / den
    else
      shear_limiter = 0
    end if
  end function shear_limiter

  !> The velocity gradient G_ab = d v_b/d x_a and the acceleration gradient of every particle
  !> (the accelerations of the last force evaluation), linearly exact: with the sums on the
  !> symmetrised kernel gradient (as CALCDIVV)
  !>   T_ab = -sum_j m_j Dbar_ij (r_ij)_a (v_ij)_b,   M_ab = -sum_j m_j Dbar_ij (r_ij)_a (r_ij)_b,
  !> a linear field v_b = G_ab x_a gives T = M G exactly, so G = M^-1 T (the standard SPH
  !> estimate takes M = rho I, which holds only inside a uniform lattice); the same for grad a.
  !> Where M is near singular (too few or flat neighbours: det M < 1e-3 (tr M/3)^3) the
  !> standard estimate is kept. Then DIVV = tr G, CURLV = |curl v| and ddivv_i = div a -
  !> G_ab G_ba, the rate of change of div v along the flow (Cullen & Dehnen 2010, eq. 9 and
  !> sect. 2.3), for switch_update.
  subroutine switch_gradients()
    integer :: i, ii, n
    real(dp) :: t(3, 3), ta(3, 3), m(3, 3), minv(3, 3), g(3, 3), ga(3, 3), det, tr
    n = npart
    call sized_buffer(gwork, ngsum * n, exact=.true.)
    call sized_buffer(bdw, longest_list(), exact=.false.)
    gwork = 0
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      call owner_gradients(i, nbr_start(ii), nbr_end(ii), nbr_list, bdw, gwork)
    end do
    call sum_reduce(gwork)
    call sized_buffer(ddivv, n, exact=.true.)
    do i = 1, n
      associate (s => gwork((i - 1) * ngsum + 1:i * ngsum))
        ! s(3(a-1)+b) = T_ab, s(9+3(a-1)+b) the same for a, s(19:24) = -M (xx xy xz yy yz zz)
        t = reshape(s(1:9), [3, 3], order=[2, 1])
        ta = reshape(s(10:18), [3, 3], order=[2, 1])
        m = -reshape([s(19), s(20), s(21), s(20), s(22), s(23), s(21), s(23), s(24)], [3, 3])
      end associate
      call inverse_moment(m, minv, det)
      tr = (m(1, 1) + m(2, 2) + m(3, 3)) / 3
      if (tr > 0 .and. det > 1.0e-3_dp * tr**3) then
        g = matmul(minv, t)
        ga = matmul(minv, ta)
      else
        g = t / rho(i)
        ga = ta / rho(i)
      end if
      divv(i) = g(1, 1) + g(2, 2) + g(3, 3)
      curlv(i) = sqrt((g(2, 3) - g(3, 2))**2 + (g(3, 1) - g(1, 3))**2 + (g(1, 2) - g(2, 1))**2)
      ddivv(i) = ga(1, 1) + ga(2, 2) + ga(3, 3) - sum(g * transpose(g))
    end do
  end subroutine switch_gradients

  !> The inverse of a symmetric 3 x 3 matrix by its adjugate, and its determinant (minv = 0
  !> where det = 0).
  pure subroutine inverse_moment(m, minv, det)
    real(dp), intent(in) :: m(3, 3)
    real(dp), intent(out) :: minv(3, 3), det
    minv(1, 1) = m(2, 2) * m(3, 3) - m(2, 3) * m(3, 2)
    minv(1, 2) = m(1, 3) * m(3, 2) - m(1, 2) * m(3, 3)
    minv(1, 3) = m(1, 2) * m(2, 3) - m(1, 3) * m(2, 2)
    minv(2, 1) = m(2, 3) * m(3, 1) - m(2, 1) * m(3, 3)
    minv(2, 2) = m(1, 1) * m(3, 3) - m(1, 3) * m(3, 1)
    minv(2, 3) = m(1, 3) * m(2, 1) - m(1, 1) * m(2, 3)
    minv(3, 1) = m(2, 1) * m(3, 2) - m(2, 2) * m(3, 1)
    minv(3, 2) = m(1, 2) * m(3, 1) - m(1, 1) * m(3, 2)
    minv(3, 3) = m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)
    det = m(1, 1) * minv(1, 1) + m(1, 2) * minv(2, 1) + m(1, 3) * minv(3, 1)
    if (det /= 0) then
      minv = minv / det
    else
      minv = 0
    end if
  end subroutine inverse_moment

  !> The sums of switch_gradients over owner i's list (halves to i and j, as owner_divv), the
  !> ngsum sums of a particle side by side in g (one or two cache lines per particle).
  subroutine owner_gradients(i, k1, k2, list, bw, g)
    integer, intent(in) :: i, k1, k2, list(*)
    real(dp), intent(inout) :: bw(*), g(*)
    integer :: k, j, bj
    real(dp) :: hi2inv, hi5inv, r(3), dv(3), da(3), halfmi, halfmj, dij, t(ngsum), own(ngsum)
    hi2inv = 1.0_dp / (hp(i) * hp(i))
    hi5inv = hi2inv * hi2inv / hp(i)
    halfmi = 0.5_dp * am(i)
    do k = 1, k2 - k1 + 1
      j = list(k1 + k - 1)
      bw(k) = (x(i) - x(j))**2 + (y(i) - y(j))**2 + (z(i) - z(j))**2
    end do
    call kernel_dw_block(nkernel, k2 - k1 + 1, hi2inv, hi5inv, bw)
    own = 0
    do k = 1, k2 - k1 + 1
      j = list(k1 + k - 1)
      if (j == i) cycle
      r = [x(i) - x(j), y(i) - y(j), z(i) - z(j)]
      dv = [vx(i) - vx(j), vy(i) - vy(j), vz(i) - vz(j)]
      da = [vxdot(i) - vxdot(j), vydot(i) - vydot(j), vzdot(i) - vzdot(j)]
      dij = bw(k)
      ! -(v_ij)_b r_a D, -(a_ij)_b r_a D and r_a r_b D: T, its acceleration twin and -M,
      ! before the masses (the pair's reaction at j has the same products: r and v_ij flip)
      t(1:3) = -dv * r(1) * dij
      t(4:6) = -dv * r(2) * dij
      t(7:9) = -dv * r(3) * dij
      t(10:12) = -da * r(1) * dij
      t(13:15) = -da * r(2) * dij
      t(16:18) = -da * r(3) * dij
      t(19:21) = r * r(1) * dij
      t(22:23) = r(2:3) * r(2) * dij
      t(24) = r(3) * r(3) * dij
      halfmj = 0.5_dp * am(j)
      own = own + halfmj * t
      bj = (j - 1) * ngsum
      g(bj + 1:bj + ngsum) = g(bj + 1:bj + ngsum) + halfmi * t
    end do
    g((i - 1) * ngsum + 1:i * ngsum) = g((i - 1) * ngsum + 1:i * ngsum) + own
  end subroutine owner_gradients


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
