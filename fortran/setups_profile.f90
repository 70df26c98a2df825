!> setups_profile: INAME 'erg', a single star from a stellar-evolution profile (StarSmasher's
!> setup name; PROFILEFILE, STELLAREVOLUTIONCODETYPE = 1 for MESA, module mesa_profile).
!>
!> Placement: a stretched lattice (Herant 1994, MmSAI 65, 1019; the "stretch map" of
!> Phantom's set_sphere): the jittered FCC lattice of setups_single is cut to the unit ball,
!> its points are ranked by radius, and point k of rank j moves along its direction to the
!> radius r where the particle count enclosed, N(r) = int n dV with the number density
!> n ~ rho^DENSITYEXPONENT, is the fraction (j - 1/2)/N_p of the total; the masses are
!> rho(r)^(1-DENSITYEXPONENT), scaled to the star's mass. DENSITYEXPONENT = 1 gives equal
!> masses (StarSmasher's choice): in the Sun (5000 particles, relaxed to t = 5) 5% of them lie
!> beyond r = 0.6 R, where their SPH density is 40% above the profile's; 0.5 (the default)
!> puts 29% there and the excess falls to 9%; at 20k particles the relaxed Sun then matches
!> the profile's density to 1.6% rms over 0.05 < r/R < 0.9 (README, Setups). The lattice keeps
!> its local order (no Poisson noise). N of &INPUT is the lattice's target count.
!> Each particle takes from the profile at its mass coordinate (linear in the enclosed mass):
!> the composition (mu of full ionisation; NEOS = 1), and its thermal state:
!>   NEOS = 1: the specific entropy of gas + radiation at the profile's rho and P (module eos,
!>             T from (rho, P) first), then u at the particle's own SPH density and that
!>             entropy, so the star starts on the profile's adiabats at the density SPH gives it;
!>   NEOS = 0: A = P/rho^GAM of the profile (LFSTART turns it into u for NINTVAR = 2).
!> h: (4 pi/3)(2h)^3 n = NNOPT with n = rho/m of the profile, then the run's h solve (NGRADH = 1)
!> or the ten NENE + ADJUST passes of OPTHP2 (NGRADH = 0).
!> Units: mass MUNIT [g], length RUNIT [cm], G = 1 (module eos).
!> MCO > 0: a softened point mass of MCO (softening HCO) at the centre replaces the profile's
!> innermost MCO of mass (module point_masses); the gas takes the profile above that mass
!> coordinate and is relaxed around it (the point mass stays at the centre while relaxing).
!> Refused, naming the variable: a blank PROFILEFILE, a star larger than the NGR = 1 box, MCO at
!> or above the star's mass.
!> Run-time parameters: PROFILEFILE, STELLAREVOLUTIONCODETYPE, N, NNOPT, NEOS, NINTVAR, GAM,
!> MUNIT, RUNIT, NGR and the box.
module setups_profile
  use kinds, only: dp, pi
  use params, only: profilefile, densityexponent, mco, hco, n_input, nnopt, neos, gam, munit, runit, ngr, ngradh, quiet, &
       xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax
  use state, only: allocate_state, npart, nleft, x, y, z, vx, vy, vz, am, hp, a, rho, &
       molweight, ensure_molweight, clear_point_masses, add_point_mass
  use parallel, only: gravquant, is_root, repr_real
  use mesa_profile, only: stellar_profile, read_mesa_profile
  use setups_single, only: lattice_place, seed_setup
  use eos, only: gas_constant, radiation_constant, temperature_from_p, temperature_from_s, &
       gas_rad_entropy, gas_rad_energy, mean_molecular_weight, grav_cgs
  use neighbours, only: nene, adjust
  use density, only: nene_rhos
  use integrator, only: lfstart
  implicit none
  private
  public :: setuperg, profile_particles

contains

  !> SETUP 'erg': the star of PROFILEFILE into the state, then LFSTART.
  subroutine setuperg(ierr, errmsg)
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    real(dp), allocatable :: px(:), py(:), pz(:), pm(:), ph(:), pa(:), pmu(:), ps(:)
    real(dp) :: radius, rg, ar
    integer :: np, pass, i
    call profile_particles(np, px, py, pz, pm, ph, pa, pmu, ps, radius, ierr, errmsg)
    if (ierr /= 0) return
    if (ngr == 1) then
      if (radius > min(-xgrmin, xgrmax, -ygrmin, ygrmax, -zgrmin, zgrmax)) then
        ierr = 2
        errmsg = 'sph.input: the star of PROFILEFILE='//trim(profilefile)//' (radius '// &
             repr_real(radius)//' in RUNIT) does not fit the NGR=1 gravity box XGRMIN..ZGRMAX'
        return
      end if
    end if
    call allocate_state(np)
    x = px; y = py; z = pz; am = pm; hp = ph; a = pa
    call clear_point_masses()
    if (mco > 0) call add_point_mass(mco, 0.0_dp, 0.0_dp, 0.0_dp, hco)
    vx = 0; vy = 0; vz = 0
    nleft = np
    if (neos == 1) then
      call ensure_molweight(1.0_dp)
      molweight = pmu
    end if
    call gravquant(npart)
    if (ngradh == 0) then
      ! OPTHP2's passes from the profile's h
      do pass = 1, 10
        call nene(.false., h_passes=.true.)
        call adjust()
      end do
    end if
    if (neos == 1) then
      ! u at each particle's SPH density on its profile adiabat (a holds a provisional u > 0)
      call nene_rhos(.false.)
      rg = gas_constant(); ar = radiation_constant()
      do i = 1, npart
        a(i) = gas_rad_energy(rho(i), temperature_from_s(rho(i), ps(i), molweight(i), rg, ar), &
             molweight(i), rg, ar)
        if (.not. a(i) > 0) then
          ierr = 2
          write(errmsg, '(a,i0,a)') trim(profilefile)//': particle ', i, ': no temperature '// &
               'on its profile adiabat at its SPH density'
          return
        end if
      end do
      call lfstart(a_is_entropic=.false.)
    else
      call lfstart()
    end if
    if (is_root() .and. .not. quiet) write(*, '(a,i0,a,a)') ' erg: ', npart, &
         ' particles from ', trim(profilefile)
  end subroutine setuperg

  !> The particles of the star of PROFILEFILE (module header): positions about the origin, masses,
  !> h guesses, the thermal variable (NEOS = 1: a provisional u; else A), mu and, for NEOS = 1,
  !> the specific entropy s of each particle; radius = the star's radius in code units.
  subroutine profile_particles(np, px, py, pz, pm, ph, pa, pmu, ps, radius, ierr, errmsg)
    integer, intent(out) :: np
    real(dp), allocatable, intent(out) :: px(:), py(:), pz(:), pm(:), ph(:), pa(:), pmu(:), ps(:)
    real(dp), intent(out) :: radius
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(stellar_profile) :: prof
    real(dp), allocatable :: mq(:), rq(:), rhoq(:), pq(:), muq(:), r0(:), nq(:), prho(:)
    integer, allocatable :: order(:)
    real(dp) :: s, rho_unit, p_unit, mstar, rk, rg, ar, tk, alpha
    integer :: idum, kmax, k, j
    character(len=256) :: msg

    np = 0
    radius = 0
    if (len_trim(profilefile) == 0) then
      ierr = 2
      errmsg = "sph.input: PROFILEFILE must name the stellar profile for INAME='erg'"
      return
    end if
    call read_mesa_profile(trim(profilefile), prof, ierr, errmsg)
    if (ierr /= 0) return
    ! code units: mass MUNIT, length RUNIT, G = 1
    rho_unit = munit / runit**3
    p_unit = grav_cgs * munit**2 / runit**4
    mstar = prof%mass(prof%nz) / munit   ! the mass column at the surface
    if (mco >= mstar) then
      ierr = 2
      errmsg = 'sph.input: MCO='//repr_real(mco)//' must be below the mass '// &
           repr_real(mstar)//' (in MUNIT) of the star of PROFILEFILE='//trim(profilefile)
      return
    end if
    radius = prof%star_radius / runit
    ! the profile from the centre (m = 0, r = 0, the innermost zone's values) out
    mq = [0.0_dp, prof%mass / munit]
    rq = [0.0_dp, prof%radius / runit]
    rhoq = [prof%rho(1), prof%rho] / rho_unit
    pq = [prof%pressure(1), prof%pressure] / p_unit
    if (allocated(prof%xh)) then
      muq = mean_molecular_weight([prof%xh(1), prof%xh], [prof%yhe(1), prof%yhe], &
           [prof%zmet(1), prof%zmet])
    else
      allocate(muq(size(mq)))
      muq = 0.62_dp   ! no composition columns: ionised X = 0.7, Z = 0.02
    end if

    ! the lattice of about N points in the unit ball (FCC: sqrt(2) points per s^3)
    s = (4.0_dp * pi * sqrt(2.0_dp) / (3.0_dp * real(n_input, dp)))**(1.0_dp / 3.0_dp)
    idum = seed_setup
    call lattice_place(s, 1.0_dp, idum, np, px, py, pz, kmax, ierr, msg)
    if (ierr /= 0) then
      errmsg = 'erg: '//trim(msg)
      return
    end if
    r0 = sqrt(px**2 + py**2 + pz**2)
    order = rank_order(r0)
    ! the particle count enclosed, nq(m) = int rho^(alpha-1) dm (the number density follows
    ! rho^alpha, the masses rho^(1-alpha)), normalised to 1 at the surface
    alpha = densityexponent
    ! with a core point mass of MCO, the gas takes the profile's mass above m = MCO: its
    ! innermost particles sit where the profile encloses MCO
    allocate(nq(size(mq)))
    nq(1) = 0
    do j = 2, size(mq)
      nq(j) = nq(j - 1) + max(0.0_dp, mq(j) - max(mq(j - 1), mco)) * 0.5_dp * &
           (rhoq(j)**(alpha - 1) + rhoq(j - 1)**(alpha - 1))
    end do
    nq = nq / nq(size(nq))
    allocate(pm(np), ph(np), pa(np), pmu(np), ps(np), prho(np))
    rg = gas_constant(); ar = radiation_constant()
    do j = 1, np
      k = order(j)
      ! the count coordinate of rank j, its radius, and the profile there
      call at_count((real(j, dp) - 0.5_dp) / real(np, dp), rk, k)
      if (r0(k) > 0) then
        px(k) = px(k) * rk / r0(k); py(k) = py(k) * rk / r0(k); pz(k) = pz(k) * rk / r0(k)
      end if
    end do
    ! masses m = dM/dN, proportional to rho^(1-alpha), scaled so that they sum to the star's
    pm = prho**(1 - alpha)
    pm = pm * ((mstar - mco) / sum(pm))
    ph = 0.5_dp * (3.0_dp * real(nnopt, dp) * pm / (4.0_dp * pi * prho))**(1.0_dp / 3.0_dp)

  contains

    !> Particle k at count coordinate qk: its radius rk, and (interpolated in the count) the
    !> profile's density (prho: the masses and the h guess), thermal variable, mu and entropy.
    subroutine at_count(qk, rk_out, kk)
      real(dp), intent(in) :: qk
      real(dp), intent(out) :: rk_out
      integer, intent(in) :: kk
      integer :: lo, hi, mid
      real(dp) :: w, rhok, pk, muk
      lo = 1
      hi = size(nq)
      do while (hi - lo > 1)
        mid = (lo + hi) / 2
        if (nq(mid) < qk) then
          lo = mid
        else
          hi = mid
        end if
      end do
      w = (qk - nq(lo)) / (nq(hi) - nq(lo))
      rk_out = rq(lo) + w * (rq(hi) - rq(lo))
      rhok = rhoq(lo) + w * (rhoq(hi) - rhoq(lo))
      pk = pq(lo) + w * (pq(hi) - pq(lo))
      muk = muq(lo) + w * (muq(hi) - muq(lo))
      prho(kk) = rhok
      pmu(kk) = muk
      if (neos == 1) then
        tk = temperature_from_p(rhok, pk, muk, rg, ar)
        ps(kk) = gas_rad_entropy(rhok, tk, muk, rg, ar)
        pa(kk) = gas_rad_energy(rhok, tk, muk, rg, ar)
      else
        ps(kk) = 0
        pa(kk) = pk / rhok**gam
      end if
    end subroutine at_count

  end subroutine profile_particles

  !> The indices that sort r ascending (a heap sort: N log N, no recursion).
  function rank_order(r) result(idx)
    real(dp), intent(in) :: r(:)
    integer, allocatable :: idx(:)
    integer :: n, i, k, root, child, tmp
    n = size(r)
    idx = [(i, i = 1, n)]
    do k = n / 2, 1, -1
      call sift(k, n)
    end do
    do k = n, 2, -1
      tmp = idx(1); idx(1) = idx(k); idx(k) = tmp
      call sift(1, k - 1)
    end do
  contains
    subroutine sift(start, last)
      integer, intent(in) :: start, last
      root = start
      do
        child = 2 * root
        if (child > last) exit
        if (child < last) then
          if (r(idx(child + 1)) > r(idx(child))) child = child + 1
        end if
        if (r(idx(root)) >= r(idx(child))) exit
        tmp = idx(root); idx(root) = idx(child); idx(child) = tmp
        root = child
      end do
    end subroutine sift
  end function rank_order

end module setups_profile
