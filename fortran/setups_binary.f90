!> setups_binary: the initial conditions of the binary and collision setups of StarCrash 1.0,
!> and the readers of the relaxed-star files pos.sph / pos2.sph and axes1.sph / axes2.sph.
!>
!>   2cs, 2cm, 2cr   corotating binary of two equal stars (lattice, Monte Carlo, pos.sph),
!>                   star 1 at -SEP0/2 and star 2 at +SEP0/2 on the x axis     (spec §9.7)
!>   2qs, 2qm, 2qr   the same with q = M2/M1 = QDAR < 1 and R2 = RNS q^((G-2)/(3G-4)), star 1
!>                   at -q SEP0/(1+q), star 2 at +SEP0/(1+q); OPTHP3 (2qm)       (spec §9.4, §9.8)
!>   2i1, 2iq        irrotational binary from relaxed stars deformed by the axes files:
!>                   Omega from the net forces (RELAX with NRELAX = 2, TRELAX = 1000, NAV = 0
!>                   for one VDOTS), then v = orbital motion + the Riemann-S internal flow
!>                   v = Omega(0, x_cm) + Omega (a1^2-a2^2)/(a1^2+a2^2) (y, x0)   (spec §9.9)
!>   hy1, hyq        hyperbolic encounter with periastron RP and speed at infinity VPEAK, the
!>                   stars on the box diagonal at separation SEP0                 (spec §9.10);
!>                   with E0 >= 0 (StarSmasher's name) instead the Kepler orbit of periastron
!>                   RP and eccentricity E0 (bound, parabolic or hyperbolic), starting at SEP0
!>                   or, for SEP0 = 0, where the stars are undisturbed (encounter_separation)
!>   pos.sph         header (2I6,4E15.7) N, NNOPT, HMIN, HMAX, GAM, field 6; then N lines
!>                   (7E15.7) x, y, z, m, h, rho, A                                (spec §9.11)
!> Every setup ends with LFSTART (§8.3); 2cs..2qr start at rest in the corotating frame.
!>
!> Sane deviations from StarCrash 1.0 (spec §11; README "Differences"):
!> * B9  (2qm): star 1's h comes from OPTHP2 on star 1 alone and star 2's from OPTHP3 on star 2
!>       alone (each with its own particle count), before the stars are moved apart; star 2's
!>       guess is the OPTHP2 formula with (M2, R2, n2), R factor included.
!> * B10 (2qr, 2iq): NLEFT is the particle count of pos.sph (a warning when sph.input's N
!>       differs); the centre of mass of each star is taken over its own particles.
!> * B12 (2qr): star 2 goes to +SEP0/(1+q), not +SEP0/(2(1+q)).
!> * B8  (2i1, 2iq): the neighbour lists are rebuilt after the ten ADJUST passes, before RHOS
!>       and the Omega estimate (the original used the stale lists of the old h).
!> * B15: density-table indices clamped, OPTHP guesses with a floor density (setups_single).
!> * B24: the sixth header field of pos.sph (TRELAX by intent, YGRLIM in files from the
!>       original b2pos) is not used: TRELAX comes from sph.input.
!> * Every star is centred on its own mass-weighted centre of mass before the placement, and
!>       the offsets use the actual star masses, so the separation is exactly SEP0 and the
!>       system's centre of mass is at the origin (the original left the lattice / Monte Carlo
!>       / pos.sph offsets of 2qs, 2qm, 2cr, 2qr, hy1, hyq in place; CMADJ removed them while
!>       relaxing, but not in a dynamical run).
!> * 2i1 and 2iq force NRELAX = 0 with a message (the original did it silently, B27) and keep
!>       the TRELAX of sph.input. 2i1 keeps star 1 at +x (B27, documented).
!>
!> Run-time parameters (params): N, NNOPT, GAM, AMNS, RNS, SEP0, QDAR, RP, VPEAK, E0, NAV,
!> NRELAX, TRELAX, HMIN, HMAX. Constants: seed -2391, 10 (OPTHP2) and 5 (OPTHP3) (NENE, ADJUST)
!> passes, TRELAX = 1000 for the Omega estimate (spec Appendix A).
module setups_binary
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  use kinds, only: dp, sp
  use params, only: n_input, nnopt, gam, amns, rns, sep0, qdar, rp, vpeak, e0, hmin, hmax, &
       nav, nrelax, trelax, quiet, neos, nintvar, munit, runit, meanmu, ngradh, ngr
  use state, only: allocate_state, npart, nleft, x, y, z, am, hp, a, rho, vx, vy, vz, omega2, &
       molweight, ensure_molweight, por2, add_point_mass, nptm, ptm_x, ptm_y, ptm_vx, ptm_vy, &
       ptm_vz
  use parallel, only: gravquant, is_root, repr_real
  use neighbours, only: nene, adjust
  use density, only: rhos, nene_rhos
  use forces, only: vdots
  use integrator, only: lfstart
  use setups_single, only: polytrope_table, lattice_spacing, lattice_place, lattice_masses, &
       lattice_h, mc_place, opthp2_guess, subtract_com, seed_setup, setup1es_particles, &
       setup1em_particles
  implicit none
  private

  !> One star's particles (positions about any origin, masses, h, A, rho); from a pos.sph with
  !> its physics file (read_star_physics): holds_u (the A column is u, NINTVAR = 2) and the
  !> mean molecular weights mu (NEOS = 1).
  type, public :: star_t
    integer :: n = 0
    real(dp), allocatable :: x(:), y(:), z(:), m(:), h(:), a(:), rho(:)
    logical :: holds_u = .false.
    real(dp), allocatable :: mu(:)
    integer :: nptm = 0                 !< point masses of the star (pos.phys): m, x, y, z, h
    real(dp), allocatable :: ptm(:,:)   !< (5, nptm), in the frame of the particles
  end type star_t

  !> The header line of pos.sph (spec §9.11). field6 is TRELAX by intent and YGRLIM in files
  !> written by the original b2pos (§11 B24); it is reported, never used.
  type, public :: pos_header_t
    integer  :: n = 0, nnopt = 0
    real(dp) :: hmin = 0, hmax = 0, gam = 0, field6 = 0
  end type pos_header_t

  public :: setup2cs, setup2cm, setup2cr, setup2qs, setup2qm, setup2qr, setup2i1, setup2iq, &
       setuphyp1, setuphypq, opthp3, read_pos, read_axes, secondary_radius, hyperbolic_orbit, &
       kepler_orbit, encounter_separation

  integer,  parameter :: opthp2_passes = 10     !< OPTHP2 (NENE, ADJUST) passes (§9.3)
  integer,  parameter :: opthp3_passes = 5      !< OPTHP3 passes (§9.4)
  integer,  parameter :: irr_passes = 10        !< passes before the Omega estimate (§9.9)
  real(dp), parameter :: trelax_omega = 1000.0_dp  !< TRELAX of the Omega estimate (§9.9)
  !> An encounter on the Kepler orbit of E0 >= 0 with SEP0 = 0 starts where the companion's
  !> tidal acceleration across each star, 2 M_j R_i / r^3, is this fraction of the star's
  !> surface gravity M_i / R_i^2 (r = 5.8 R for two equal stars)
  real(dp), parameter :: tide_start = 0.01_dp
  integer,  parameter :: linelen = 2048
  !> the A of the adopted stars is u (stars from pos.sph files of NINTVAR = 2 runs): LFSTART
  !> keeps it
  logical :: stars_hold_u = .false.

contains

  logical function talk()
    talk = is_root() .and. .not. quiet
  end function talk

  ! ------------------------------------------------------------------------------------------
  ! Small pieces (pure where possible, used by the tests through the setups)
  ! ------------------------------------------------------------------------------------------

  !> Radius of the secondary for mass ratio q at equal K: R2 = R q^((G-2)/(3G-4)) (§9.8).
  !> G <= 4/3 has no such relation ("illegal gamma"); q must lie in (0, 1].
  subroutine secondary_radius(who, g, q, radius, r2, ierr, errmsg)
    character(len=*), intent(in)  :: who
    real(dp),         intent(in)  :: g, q, radius
    real(dp),         intent(out) :: r2
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    r2 = 0
    ierr = 1
    if (.not. (g > 4.0_dp / 3.0_dp)) then
      write(errmsg, '(a,es12.5,a)') who//': illegal gamma: &INPUT GAM =', g, &
           ' must be > 4/3 for a mass ratio QDAR < 1 (R2 = RNS QDAR**((GAM-2)/(3GAM-4)))'
    else if (.not. (q > 0 .and. q <= 1)) then
      write(errmsg, '(a,es12.5,a)') who//': &INPUT QDAR =', q, ' must be in (0, 1]'
    else
      r2 = radius * q**((g - 2.0_dp) / (3.0_dp * g - 4.0_dp))
      ierr = 0
      errmsg = ''
    end if
  end subroutine secondary_radius

  !> The hyperbolic orbit of §9.10 for total mass mt, periastron rperi, speed at infinity vinf
  !> and initial separation r0: impact parameter b, periastron speed vperi and the radius
  !> rmin = vinf b/vperi it implies (a check against rperi), the speed v0 at r0 and its
  !> transverse and radial (approaching) parts vt, vr.
  pure subroutine hyperbolic_orbit(mt, rperi, vinf, r0, b, vperi, rmin, v0, vt, vr, ierr, errmsg)
    real(dp),         intent(in)  :: mt, rperi, vinf, r0
    real(dp),         intent(out) :: b, vperi, rmin, v0, vt, vr
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    real(dp) :: vphi2, vr2
    b = 0; vperi = 0; rmin = 0; v0 = 0; vt = 0; vr = 0
    ierr = 1
    if (.not. (rperi > 0)) then
      write(errmsg, '(a,es12.5,a)') 'hyperbolic setup: &INPUT RP =', rperi, ' must be > 0'
      return
    else if (.not. (vinf > 0)) then
      write(errmsg, '(a,es12.5,a)') 'hyperbolic setup: &INPUT VPEAK =', vinf, ' must be > 0'
      return
    else if (.not. (r0 >= rperi)) then
      write(errmsg, '(a,es12.5,a,es12.5,a)') 'hyperbolic setup: &INPUT SEP0 =', r0, &
           ' must be >= RP =', rperi, ' (the stars start on the orbit)'
      return
    end if
    b = sqrt(rperi**2 + 2.0_dp * mt * rperi / vinf**2)
    vphi2 = mt / b
    vperi = vphi2 / vinf + sqrt(vinf**2 + vphi2**2 / vinf**2)
    rmin = vinf * b / vperi
    v0 = sqrt(vinf**2 + 2.0_dp * mt / r0)
    vt = vinf * b / r0
    vr2 = v0**2 - vt**2
    vr = sqrt(max(vr2, 0.0_dp))
    ierr = 0
    errmsg = ''
  end subroutine hyperbolic_orbit

  !> The relative Kepler orbit of total mass mt with periastron rperi and eccentricity
  !> ecc >= 0 (< 1 bound, 1 parabolic, > 1 hyperbolic) at a separation r between rperi and
  !> the apocentre: the relative speed v from the vis-viva v^2 = mt (2/r - (1-ecc)/rperi),
  !> its transverse part vt = l/r with l^2 = mt rperi (1+ecc) and its radial part vr
  !> (approaching), and the time tperi until periastron: Kepler's equation
  !> t = sqrt(a^3/mt) (E - ecc sin E), r = a (1 - ecc cos E) for ecc < 1; Barker's equation
  !> t = sqrt(2 rperi^3/mt) (D + D^3/3), D^2 = r/rperi - 1 for ecc = 1; and
  !> t = sqrt(a^3/mt) (ecc sinh F - F), r = a (ecc cosh F - 1) for ecc > 1 (Murray & Dermott
  !> 1999, sect. 2.4-2.6). A circular orbit (ecc = 0) has tperi = 0.
  pure subroutine kepler_orbit(mt, rperi, ecc, r, v, vt, vr, tperi)
    real(dp), intent(in)  :: mt, rperi, ecc, r
    real(dp), intent(out) :: v, vt, vr, tperi
    real(dp) :: sma, anomaly, d
    v = sqrt(max(mt * (2.0_dp / r - (1.0_dp - ecc) / rperi), 0.0_dp))
    vt = sqrt(mt * rperi * (1.0_dp + ecc)) / r
    vr = sqrt(max(v**2 - vt**2, 0.0_dp))
    ! at the turning points exactly (not the square root of a round-off difference)
    if (r <= rperi) vr = 0
    if (ecc < 1) then
      if (r >= rperi * (1.0_dp + ecc) / (1.0_dp - ecc)) vr = 0
    end if
    if (ecc == 0) then
      tperi = 0
    else if (ecc < 1) then
      sma = rperi / (1.0_dp - ecc)
      anomaly = acos(min(max((1.0_dp - r / sma) / ecc, -1.0_dp), 1.0_dp))
      tperi = sqrt(sma**3 / mt) * (anomaly - ecc * sin(anomaly))
    else if (ecc == 1) then
      d = sqrt(max(r / rperi - 1.0_dp, 0.0_dp))
      tperi = sqrt(2.0_dp * rperi**3 / mt) * (d + d**3 / 3.0_dp)
    else
      sma = rperi / (ecc - 1.0_dp)
      anomaly = acosh(max((r / sma + 1.0_dp) / ecc, 1.0_dp))
      tperi = sqrt(sma**3 / mt) * (ecc * sinh(anomaly) - anomaly)
    end if
  end subroutine kepler_orbit

  !> The separation r0 at which an encounter on the Kepler orbit of periastron rperi and
  !> eccentricity ecc starts, for stars of masses m1, m2 and radii r1, r2 (their outermost
  !> particles). sep_given > 0 is taken as it is, if it lies on the orbit (rperi <= r0 <= the
  !> apocentre rperi (1+ecc)/(1-ecc) of a bound orbit). sep_given = 0 chooses where each
  !> star is undisturbed: the companion's tidal acceleration across it, 2 m_j r_i/r0^3, is
  !> tide_start of its surface gravity m_i/r_i^2, so r0 = max_i r_i (2 m_j/(tide_start
  !> m_i))^(1/3); at least rperi, and at most the apocentre (how = 'apocentre': the stars then
  !> start closer than undisturbed, which the setup reports). how says which: 'given',
  !> 'undisturbed', 'periastron' or 'apocentre'.
  pure subroutine encounter_separation(m1, m2, r1, r2, rperi, ecc, sep_given, r0, how, ierr, &
       errmsg)
    real(dp),         intent(in)  :: m1, m2, r1, r2, rperi, ecc, sep_given
    real(dp),         intent(out) :: r0
    character(len=*), intent(out) :: how
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    real(dp) :: apo
    ierr = 0
    errmsg = ''
    apo = huge(apo)
    if (ecc < 1) apo = rperi * (1.0_dp + ecc) / (1.0_dp - ecc)
    if (sep_given > 0) then
      r0 = sep_given
      how = 'given'
      if (.not. r0 >= rperi) then
        ierr = 1
        write(errmsg, '(a,es12.5,a,es12.5,a)') '&INPUT SEP0 =', r0, ' must be >= RP =', rperi, &
             ' (the stars start on the orbit)'
      else if (r0 > apo) then
        ierr = 1
        write(errmsg, '(a,es12.5,a,es12.5,a,es12.5,a)') '&INPUT SEP0 =', r0, &
             ' must be <= the apocentre RP (1+E0)/(1-E0) =', apo, ' of the orbit of E0 =', ecc, &
             ' (or 0: the setup chooses it)'
      end if
      return
    end if
    r0 = max(r1 * (2.0_dp * m2 / (tide_start * m1))**(1.0_dp / 3.0_dp), &
         r2 * (2.0_dp * m1 / (tide_start * m2))**(1.0_dp / 3.0_dp))
    how = 'undisturbed'
    if (r0 < rperi) then
      r0 = rperi
      how = 'periastron'
    end if
    if (r0 > apo) then
      r0 = apo
      how = 'apocentre'
    end if
  end subroutine encounter_separation

  !> Distance of a star's outermost particle from its centre of mass (point masses included
  !> in the centre).
  pure real(dp) function star_radius(s)
    type(star_t), intent(in) :: s
    real(dp) :: mass, c(3)
    call star_com(s, mass, c)
    star_radius = sqrt(maxval((s%x - c(1))**2 + (s%y - c(2))**2 + (s%z - c(3))**2))
  end function star_radius

  !> Mass and mass-weighted centre of a star.
  pure subroutine star_com(s, mass, c)
    type(star_t), intent(in)  :: s
    real(dp),     intent(out) :: mass, c(3)
    integer :: k
    mass = sum(s%m)
    c = 0
    if (mass > 0) c = [sum(s%m * s%x), sum(s%m * s%y), sum(s%m * s%z)] / mass
    if (s%nptm == 0) return
    ! with the star's point masses (pos.phys)
    c = c * mass
    do k = 1, s%nptm
      c = c + s%ptm(1, k) * s%ptm(2:4, k)
      mass = mass + s%ptm(1, k)
    end do
    c = c / mass
  end subroutine star_com

  !> Move a star so that its centre of mass (its point masses included) is at the origin.
  pure subroutine recentre(s)
    type(star_t), intent(inout) :: s
    real(dp) :: mass, c(3)
    integer :: k
    if (s%nptm == 0) then
      call subtract_com(s%x, s%y, s%z, s%m)
      return
    end if
    call star_com(s, mass, c)
    s%x = s%x - c(1); s%y = s%y - c(2); s%z = s%z - c(3)
    do k = 1, s%nptm
      s%ptm(2:4, k) = s%ptm(2:4, k) - c
    end do
  end subroutine recentre

  !> Place the stars on the x axis at separation SEP0 with the system COM at the origin:
  !> star 1 at side*M2/(M1+M2)*SEP0 and star 2 at -side*M1/(M1+M2)*SEP0 (side = -1 is the
  !> usual star 1 on -x; 2i1 uses side = +1, spec §9.9 / B27). Both stars are centred first.
  subroutine place_on_x(who, s1, s2, side)
    character(len=*), intent(in)    :: who
    type(star_t),     intent(inout) :: s1, s2
    real(dp),         intent(in)    :: side
    real(dp) :: m1, m2, c(3), d1, d2
    call recentre(s1)
    call recentre(s2)
    call star_com(s1, m1, c)
    call star_com(s2, m2, c)
    d1 = side * m2 / (m1 + m2) * sep0
    d2 = -side * m1 / (m1 + m2) * sep0
    call shift_star(s1, [d1, 0.0_dp, 0.0_dp])
    call shift_star(s2, [d2, 0.0_dp, 0.0_dp])
    if (talk()) then
      write(*, '(1x,a,a,i0,a,i0)') who, ': NLEFT= ', s1%n, '   N= ', s1%n + s2%n
      write(*, '(1x,a,a,es15.7,a,es15.7,a,es15.7)') who, ': SEP0=', sep0, &
           '  star 1 at x=', d1, '  star 2 at x=', d2
    end if
  end subroutine place_on_x

  !> Move a star (its particles and point masses) by d.
  pure subroutine shift_star(s, d)
    type(star_t), intent(inout) :: s
    real(dp),     intent(in)    :: d(3)
    integer :: k
    s%x = s%x + d(1); s%y = s%y + d(2); s%z = s%z + d(3)
    do k = 1, s%nptm
      s%ptm(2:4, k) = s%ptm(2:4, k) + d
    end do
  end subroutine shift_star

  !> The binary separation must be positive (&INPUT SEP0).
  subroutine check_sep0(who, ierr, errmsg)
    character(len=*), intent(in)  :: who
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    ierr = 0
    errmsg = ''
    if (.not. (sep0 > 0 .and. sep0 < huge(sep0))) then
      ierr = 1
      write(errmsg, '(a,es12.5,a)') who//': &INPUT SEP0 =', sep0, &
           ' must be > 0 (the binary separation)'
    end if
  end subroutine check_sep0

  !> Put star 1 (1..NLEFT) and star 2 into a freshly allocated state, at rest.
  subroutine adopt_binary(s1, s2)
    type(star_t), intent(in) :: s1, s2
    integer :: n1, n, k
    n1 = s1%n
    n = s1%n + s2%n
    call allocate_state(n)
    x(1:n1) = s1%x;   x(n1+1:n) = s2%x
    y(1:n1) = s1%y;   y(n1+1:n) = s2%y
    z(1:n1) = s1%z;   z(n1+1:n) = s2%z
    am(1:n1) = s1%m;  am(n1+1:n) = s2%m
    hp(1:n1) = s1%h;  hp(n1+1:n) = s2%h
    a(1:n1) = s1%a;   a(n1+1:n) = s2%a
    rho(1:n1) = s1%rho; rho(n1+1:n) = s2%rho
    nleft = n1
    if (neos == 1) then
      ! the stars' compositions (pos.sph physics files), else MEANMU
      call ensure_molweight(meanmu)
      if (allocated(s1%mu)) molweight(1:n1) = s1%mu
      if (allocated(s2%mu)) molweight(n1+1:n) = s2%mu
    end if
    stars_hold_u = s1%holds_u
    ! the stars' point masses (pos.phys), at rest where their star put them: star 1's first
    do k = 1, s1%nptm
      call add_point_mass(s1%ptm(1, k), s1%ptm(2, k), s1%ptm(3, k), s1%ptm(4, k), s1%ptm(5, k))
    end do
    do k = 1, s2%nptm
      call add_point_mass(s2%ptm(1, k), s2%ptm(2, k), s2%ptm(3, k), s2%ptm(4, k), s2%ptm(5, k))
    end do
    call gravquant(npart)
  end subroutine adopt_binary

  !> (NENE, ADJUST) passes on one star alone (the state is borrowed and left holding it);
  !> s%h is updated. who labels the printed h range.
  subroutine h_passes(s, npasses, who)
    type(star_t),     intent(inout) :: s
    integer,          intent(in)    :: npasses
    character(len=*), intent(in)    :: who
    integer :: pass, n
    n = s%n
    call allocate_state(n)
    x = s%x; y = s%y; z = s%z; am = s%m; hp = s%h; a = s%a
    nleft = n
    call gravquant(npart)
    do pass = 1, npasses
      call nene(.false., h_passes=.true.)
      call adjust()
      if (talk()) write(*, '(1x,a,a,i3,a,2es16.8)') who, ': pass', pass, ' HPMIN, HPMAX=', &
           minval(hp), maxval(hp)
    end do
    s%h = hp(1:n)
  end subroutine h_passes

  !> Allocate the arrays of a star of n particles (zeroed).
  pure subroutine star_alloc(s, n)
    type(star_t), intent(inout) :: s
    integer,      intent(in)    :: n
    if (allocated(s%x)) deallocate(s%x, s%y, s%z, s%m, s%h, s%a, s%rho)
    s%n = n
    allocate(s%x(n), s%y(n), s%z(n), s%m(n), s%h(n), s%a(n), s%rho(n))
    s%x = 0; s%y = 0; s%z = 0; s%m = 0; s%h = 0; s%a = 0; s%rho = 0
  end subroutine star_alloc

  ! ------------------------------------------------------------------------------------------
  ! File readers (spec §9.11, §9.9)
  ! ------------------------------------------------------------------------------------------

  !> Parse k reals from one line: fixed columns of 15 (Ew.d, which also reads an exponent
  !> without its letter) when the line has exactly that length, else list-directed.
  subroutine parse_reals(line, k, v, ios)
    character(len=*), intent(in)  :: line
    integer,          intent(in)  :: k
    real(dp),         intent(out) :: v(k)
    integer,          intent(out) :: ios
    character(len=16) :: fmt
    v = 0
    if (len_trim(line) == 15 * k) then
      write(fmt, '(a,i0,a)') '(', k, 'e15.7)'
      read(line, fmt, iostat=ios) v
    else
      read(line, *, iostat=ios) v
    end if
    if (ios == 0) then
      if (.not. all(ieee_is_finite(v))) ios = -99
    end if
  end subroutine parse_reals

  !> Read pos.sph / pos2.sph (spec §9.11) into s; who names the setup in messages. Errors
  !> name the file, the line and the field. A trailing line holding N alone (as the manual
  !> describes) is accepted; any other extra line is an error.
  subroutine read_pos(fname, who, s, hdr, ierr, errmsg)
    character(len=*),   intent(in)    :: fname, who
    type(star_t),       intent(inout) :: s
    type(pos_header_t), intent(out)   :: hdr
    integer,            intent(out)   :: ierr
    character(len=*),   intent(out)   :: errmsg
    character(len=linelen) :: line
    character(len=256) :: iom
    real(dp) :: v(7)
    integer :: unit, ios, i, ntrail

    ierr = 1
    errmsg = ''
    call star_alloc(s, 0)
    open(newunit=unit, file=fname, status='old', action='read', form='formatted', &
         iostat=ios, iomsg=iom)
    if (ios /= 0) then
      errmsg = fname//': cannot open: '//trim(iom)//' (INAME '''//who// &
           ''' starts from a relaxed star; make it with starcrash b2pos)'
      return
    end if
    read(unit, '(a)', iostat=ios) line
    if (ios /= 0 .or. len_trim(line) == 0) then
      errmsg = fname//': line 1: missing header (N, NNOPT, HMIN, HMAX, GAM, TRELAX)'
      close(unit)
      return
    end if
    if (len_trim(line) == 72) then
      read(line, '(2i6,4e15.7)', iostat=ios) hdr%n, hdr%nnopt, hdr%hmin, hdr%hmax, hdr%gam, &
           hdr%field6
    else
      read(line, *, iostat=ios) hdr%n, hdr%nnopt, hdr%hmin, hdr%hmax, hdr%gam, hdr%field6
    end if
    if (ios /= 0) then
      errmsg = fname//': line 1: cannot read the header N, NNOPT, HMIN, HMAX, GAM, TRELAX'
      close(unit)
      return
    end if
    if (hdr%n < 1) then
      write(errmsg, '(a,i0,a)') fname//': line 1: header N=', hdr%n, ' must be >= 1'
      close(unit)
      return
    end if
    call star_alloc(s, hdr%n)
    do i = 1, hdr%n
      read(unit, '(a)', iostat=ios) line
      if (ios /= 0) then
        write(errmsg, '(a,i0,a,i0,a)') fname//': the file ends after ', i - 1, ' of N=', &
             hdr%n, ' particle lines'
        close(unit)
        return
      end if
      call parse_reals(line, 7, v, ios)
      if (ios /= 0) then
        write(errmsg, '(a,i0,a)') fname//': line ', i + 1, &
             ': cannot read 7 finite reals (x, y, z, m, h, rho, A)'
        close(unit)
        return
      end if
      if (.not. (v(4) > 0)) then
        write(errmsg, '(a,i0,a)') fname//': line ', i + 1, ': mass m must be > 0'
        close(unit)
        return
      end if
      if (.not. (v(5) > 0)) then
        write(errmsg, '(a,i0,a)') fname//': line ', i + 1, ': smoothing length h must be > 0'
        close(unit)
        return
      end if
      s%x(i) = v(1); s%y(i) = v(2); s%z(i) = v(3)
      s%m(i) = v(4); s%h(i) = v(5); s%rho(i) = v(6); s%a(i) = v(7)
    end do
    ! Anything after the N particle lines: blank, or a line with N alone (the manual's
    ! trailing N). Otherwise the header N is wrong.
    read(unit, '(a)', iostat=ios) line
    if (ios == 0 .and. len_trim(line) > 0) then
      line = adjustl(line)
      ntrail = -1
      if (index(trim(line), ' ') == 0) read(line, *, iostat=ios) ntrail
      if (ntrail /= hdr%n) then
        write(errmsg, '(a,i0,a,i0,a)') fname//': line ', hdr%n + 2, &
             ': more lines than the header N=', hdr%n, ' particles'
        close(unit)
        return
      end if
    end if
    close(unit)
    ierr = 0
  end subroutine read_pos

  !> Read the three axis ratios of axes1.sph / axes2.sph (format 3E15.7, spec §10.10).
  subroutine read_axes(fname, who, ax, ierr, errmsg)
    character(len=*), intent(in)  :: fname, who
    real(dp),         intent(out) :: ax(3)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    character(len=linelen) :: line
    character(len=256) :: iom
    integer :: unit, ios
    ierr = 1
    ax = 1
    open(newunit=unit, file=fname, status='old', action='read', form='formatted', &
         iostat=ios, iomsg=iom)
    if (ios /= 0) then
      errmsg = fname//': cannot open: '//trim(iom)//' (INAME '''//who// &
           ''' needs the axis ratios a1, a2, a3 of the star)'
      return
    end if
    read(unit, '(a)', iostat=ios) line
    close(unit)
    if (ios == 0) call parse_reals(line, 3, ax, ios)
    if (ios /= 0) then
      errmsg = fname//': line 1: cannot read the three axis ratios a1, a2, a3'
      return
    end if
    if (.not. all(ax > 0)) then
      errmsg = fname//': line 1: the axis ratios a1, a2, a3 must be > 0'
      return
    end if
    ierr = 0
    errmsg = ''
  end subroutine read_axes

  !> Print where the header of a pos file differs from sph.input (sph.input is used).
  subroutine compare_header(who, fname, hdr)
    character(len=*),   intent(in) :: who, fname
    type(pos_header_t), intent(in) :: hdr
    if (.not. talk()) return
    if (hdr%nnopt /= nnopt) write(*, '(1x,a,a,a,a,i0,a,i0,a)') who, ': ', fname, &
         ' has NNOPT=', hdr%nnopt, '; NNOPT=', nnopt, ' of sph.input is used'
    if (differs(hdr%hmin, hmin)) write(*, '(1x,a,a,a,a,es14.6,a,es14.6,a)') who, ': ', fname, &
         ' has HMIN=', hdr%hmin, '; HMIN=', hmin, ' of sph.input is used'
    if (differs(hdr%hmax, hmax)) write(*, '(1x,a,a,a,a,es14.6,a,es14.6,a)') who, ': ', fname, &
         ' has HMAX=', hdr%hmax, '; HMAX=', hmax, ' of sph.input is used'
    if (differs(hdr%gam, gam)) write(*, '(1x,a,a,a,a,es14.6,a,es14.6,a)') who, ': WARNING: ', &
         fname, ' has GAM=', hdr%gam, '; GAM=', gam, ' of sph.input is used, its A values are not'
    write(*, '(1x,a,a,i0,a,a)') who, ': ', hdr%n, ' particles read from ', fname
  contains
    logical function differs(u, v)
      real(dp), intent(in) :: u, v
      differs = abs(u - v) > 1.0e-6_dp * max(abs(u), abs(v))
    end function differs
  end subroutine compare_header

  !> Read a relaxed star from fname, with the header report.
  subroutine read_star(fname, who, s, ierr, errmsg)
    character(len=*), intent(in)    :: fname, who
    type(star_t),     intent(inout) :: s
    integer,          intent(out)   :: ierr
    character(len=*), intent(out)   :: errmsg
    type(pos_header_t) :: hdr
    call read_pos(fname, who, s, hdr, ierr, errmsg)
    if (ierr /= 0) return
    call compare_header(who, fname, hdr)
    call read_star_physics(fname, s, ierr, errmsg)
    if (ierr /= 0 .or. s%nptm == 0) return
    ierr = 1
    if (ngradh /= 1 .or. ngr <= 0) then
      errmsg = who//': the star of '//fname//' has point masses: they need NGRADH=1 and NGR > 0'
    else
      ierr = 0
    end if
  end subroutine read_star

  !> The physics file of a pos file (pos.sph -> pos.phys), written by `starcrash b2pos` from a
  !> dump with the physics record (NINTVAR = 2 or NEOS = 1; README, b2pos):
  !>   line 1 'SCPOSPHYS01', line 2 NEOS NINTVAR N NPTMASS, line 3 MUNIT RUNIT, then NPTMASS
  !>   lines m x y z h of the star's point masses (in the particles' frame; hy1 and hyq place
  !>   them with their star) and N lines of mu (NEOS = 1).
  !> NINTVAR = 2: the A column of the pos file is u. NEOS, NINTVAR and (NEOS = 1) MUNIT, RUNIT
  !> must be those of sph.input (the units to 1e-6, a 4-byte dump's precision); N that of the
  !> pos file. No physics file: the star is A (and
  !> MEANMU for NEOS = 1), as a StarCrash 1.0 pos.sph.
  subroutine read_star_physics(fname, s, ierr, errmsg)
    character(len=*), intent(in)    :: fname
    type(star_t),     intent(inout) :: s
    integer,          intent(out)   :: ierr
    character(len=*), intent(out)   :: errmsg
    character(len=:), allocatable :: pname
    character(len=linelen) :: line
    character(len=32) :: f1, f2
    integer :: unit, ios, fneos, fnint, fn, i, fnptm
    real(dp) :: fm, fr
    logical :: there
    ierr = 0
    errmsg = ''
    pname = fname
    if (len(pname) > 4) then
      if (pname(len(pname)-3:) == '.sph') pname = pname(1:len(pname)-4)
    end if
    pname = pname//'.phys'
    inquire(file=pname, exist=there)
    if (.not. there) return
    ierr = 1
    open(newunit=unit, file=pname, status='old', action='read', iostat=ios)
    if (ios /= 0) then
      errmsg = pname//': cannot open'
      return
    end if
    read(unit, '(a)', iostat=ios) line
    if (ios /= 0 .or. trim(adjustl(line)) /= 'SCPOSPHYS01') then
      errmsg = pname//": line 1: not a physics file of a pos file (expected 'SCPOSPHYS01')"
      close(unit)
      return
    end if
    read(unit, '(a)', iostat=ios) line
    fnptm = 0
    if (ios == 0) read(line, *, iostat=ios) fneos, fnint, fn, fnptm
    if (ios /= 0) read(line, *, iostat=ios) fneos, fnint, fn   ! no point-mass count: none
    if (ios /= 0) then
      errmsg = pname//': line 2: cannot read NEOS NINTVAR N NPTMASS'
      close(unit)
      return
    end if
    read(unit, *, iostat=ios) fm, fr
    if (ios /= 0) then
      errmsg = pname//': line 3: cannot read MUNIT RUNIT'
      close(unit)
      return
    end if
    write(f1, '(i0)') fn
    write(f2, '(i0)') s%n
    if (fn /= s%n) then
      errmsg = pname//': line 2: N='//trim(f1)//' but '//fname//' has '//trim(f2)//' particles'
    else if (fneos /= neos .or. fnint /= nintvar) then
      write(errmsg, '(a,i0,a,i0,a,i0,a,i0,a)') pname//': NEOS=', fneos, ', NINTVAR=', fnint, &
           '; sph.input has NEOS=', neos, ', NINTVAR=', nintvar, ': they must agree'
    else if (neos == 1 .and. (abs(fm / munit - 1) > 1e-6_dp .or. &
         abs(fr / runit - 1) > 1e-6_dp)) then
      ! (to float32 precision: the units of a 4-byte dump are rounded to it)
      errmsg = pname//': MUNIT='//repr_real(fm)//', RUNIT='//repr_real(fr)// &
           '; sph.input has MUNIT='//repr_real(munit)//', RUNIT='//repr_real(runit)// &
           ': they must agree for NEOS=1'
    end if
    if (len_trim(errmsg) > 0) then
      close(unit)
      return
    end if
    s%holds_u = (fnint == 2)
    s%nptm = max(fnptm, 0)
    allocate(s%ptm(5, s%nptm))
    do i = 1, s%nptm
      read(unit, *, iostat=ios) s%ptm(:, i)
      if (ios /= 0 .or. .not. (s%ptm(1, i) > 0 .and. s%ptm(5, i) > 0)) then
        write(errmsg, '(a,i0,a)') pname//': line ', i + 3, ': cannot read a point mass m x y '// &
             'z h with m > 0 and h > 0'
        close(unit)
        return
      end if
    end do
    if (fneos == 1) then
      allocate(s%mu(fn))
      do i = 1, fn
        read(unit, *, iostat=ios) s%mu(i)
        if (ios /= 0 .or. .not. (s%mu(i) > 0 .and. s%mu(i) < huge(fm))) then
          write(errmsg, '(a,i0,a)') pname//': line ', i + 3 + s%nptm, ': cannot read a mean '// &
               'molecular weight > 0'
          close(unit)
          return
        end if
      end do
    end if
    close(unit)
    ierr = 0
  end subroutine read_star_physics

  !> Star 1 from pos.sph, star 2 from pos2.sph (2qr, 2iq, hyq).
  subroutine read_pair(who, s1, s2, ierr, errmsg)
    character(len=*), intent(in)    :: who
    type(star_t),     intent(inout) :: s1, s2
    integer,          intent(out)   :: ierr
    character(len=*), intent(out)   :: errmsg
    call read_star('pos.sph', who, s1, ierr, errmsg)
    if (ierr /= 0) return
    call read_star('pos2.sph', who, s2, ierr, errmsg)
    if (ierr /= 0) return
    if (s1%holds_u .neqv. s2%holds_u) then
      ierr = 1
      errmsg = who//': pos.sph and pos2.sph hold different thermal variables (one has the '// &
           'physics file of a NINTVAR=2 star, the other not): relax both stars the same way'
    end if
  end subroutine read_pair

  !> B10: the star-1 count comes from pos.sph; say so when sph.input's N differs.
  subroutine warn_count(who, n1)
    character(len=*), intent(in) :: who
    integer,          intent(in) :: n1
    if (talk() .and. n1 /= n_input) write(*, '(1x,a,a,i0,a,i0,a)') who, &
         ': WARNING: sph.input N=', n_input, ' differs from the ', n1, &
         ' particles of pos.sph; NLEFT = the pos.sph count'
  end subroutine warn_count

  ! ------------------------------------------------------------------------------------------
  ! Corotating binaries, q = 1 (spec §9.7)
  ! ------------------------------------------------------------------------------------------

  !> SETUP2CS: two copies of the 1es lattice star.
  subroutine setup2cs(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    call corotating_copies('2cs', ierr, errmsg)
  end subroutine setup2cs

  !> SETUP2CM: two copies of the 1em Monte Carlo star (h from OPTHP2 on the single star).
  subroutine setup2cm(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    call corotating_copies('2cm', ierr, errmsg)
  end subroutine setup2cm

  !> SETUP2CR: two copies of the relaxed star of pos.sph.
  subroutine setup2cr(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    call corotating_copies('2cr', ierr, errmsg)
  end subroutine setup2cr

  !> The equal-mass corotating binaries: star 1 is the 1es lattice star ('2cs'), the 1em
  !> Monte Carlo star with OPTHP2 h ('2cm') or the relaxed star of pos.sph ('2cr'); star 2
  !> is its copy.
  subroutine corotating_copies(code, ierr, errmsg)
    character(len=3), intent(in)  :: code
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    call check_sep0(code, ierr, errmsg)
    if (ierr /= 0) return
    if (code == '2cr') then
      call read_star('pos.sph', code, s1, ierr, errmsg)
      if (ierr /= 0) return
    else
      if (code == '2cs') then
        call setup1es_particles(n_input, nnopt, gam, amns, rns, s1%n, s1%x, s1%y, s1%z, s1%m, &
             s1%h, s1%a, ierr, errmsg, verbose=talk())
      else
        call setup1em_particles(n_input, nnopt, gam, amns, rns, s1%n, s1%x, s1%y, s1%z, s1%m, &
             s1%h, s1%a, ierr, errmsg, verbose=talk())
      end if
      if (ierr /= 0) then
        errmsg = code//': '//trim(errmsg)
        return
      end if
      allocate(s1%rho(s1%n))
      s1%rho = 0
      if (code == '2cm') call h_passes(s1, opthp2_passes, 'OPTHP2')
    end if
    s2 = s1
    call start_corotating(code, s1, s2)
  end subroutine corotating_copies

  !> The end of every corotating setup: the stars on the x axis (star 1 at -x), adopted
  !> as the particles of the run, then LFSTART.
  subroutine start_corotating(code, s1, s2)
    character(len=3), intent(in)    :: code
    type(star_t),     intent(inout) :: s1, s2
    call place_on_x(code, s1, s2, -1.0_dp)
    call adopt_binary(s1, s2)
    call lfstart(a_is_entropic=.not. stars_hold_u)
  end subroutine start_corotating

  ! ------------------------------------------------------------------------------------------
  ! Corotating binaries, q = QDAR < 1 (spec §9.4, §9.8)
  ! ------------------------------------------------------------------------------------------

  !> The start of 2qs and 2qm (spec §9.4, §9.8): SEP0 and the polytrope inputs checked,
  !> star 2's mass m2 = QDAR AMNS and radius r2 (mass-radius law), for 2qm its particle count
  !> n2 = INT(QDAR N) >= 1 (0 for 2qs), and the POLY tables (rho, K) of both stars.
  subroutine unequal_stars(who, m2, r2, n2, rho1, k1, rho2, k2, ierr, errmsg)
    character(len=3),      intent(in)  :: who
    real(dp),              intent(out) :: m2, r2, k1, k2
    integer,               intent(out) :: n2
    real(dp), allocatable, intent(out) :: rho1(:), rho2(:)
    integer,               intent(out) :: ierr
    character(len=*),      intent(out) :: errmsg
    m2 = 0; r2 = 0; k1 = 0; k2 = 0; n2 = 0
    call check_sep0(who, ierr, errmsg)
    if (ierr /= 0) return
    call check_star_inputs(who, ierr, errmsg)
    if (ierr /= 0) return
    call secondary_radius(who, gam, qdar, rns, r2, ierr, errmsg)
    if (ierr /= 0) return
    m2 = qdar * amns
    if (who == '2qm') then
      n2 = int(qdar * real(n_input, dp))
      if (n2 < 1) then
        write(errmsg, '(a,i0,a)') '2qm: &INPUT N*QDAR gives n2 = ', n2, &
             ' particles for star 2 (must be >= 1)'
        ierr = 1
        return
      end if
    end if
    call polytrope_table(who, gam, amns, rns, rho1, k1, ierr, errmsg)
    if (ierr /= 0) return
    call polytrope_table(who, gam, m2, r2, rho2, k2, ierr, errmsg)
  end subroutine unequal_stars

  !> SETUP2QS: star 1 on the 1es lattice, star 2 on a lattice of the same spacing within R2
  !> (continuing the ran1 sequence), masses from each star's polytrope, A = K of star 1, one
  !> h = RNS (NNOPT/(4 NLEFT))**0.3333 for all.
  subroutine setup2qs(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    real(dp), allocatable :: rho1(:), rho2(:)
    real(dp) :: k1, k2, m2, r2, s, total1, total2, h
    integer :: idum, kmax1, kmax2, n2
    character(len=256) :: msg
    call unequal_stars('2qs', m2, r2, n2, rho1, k1, rho2, k2, ierr, errmsg)
    if (ierr /= 0) return

    idum = seed_setup
    s = lattice_spacing(n_input, rns)
    call lattice_place(s, rns, idum, s1%n, s1%x, s1%y, s1%z, kmax1, ierr, msg)
    if (ierr /= 0) then
      errmsg = '2qs: star 1: '//trim(msg)
      return
    end if
    call lattice_place(s, r2, idum, s2%n, s2%x, s2%y, s2%z, kmax2, ierr, msg)
    if (ierr /= 0) then
      errmsg = '2qs: star 2: '//trim(msg)
      return
    end if
    if (s2%n < 1) then
      errmsg = '2qs: star 2 has no lattice point inside R2 (raise N or QDAR)'
      ierr = 1
      return
    end if
    call finish_lattice_star(s1, rns, amns, rho1, total1, ierr, msg)
    if (ierr == 0) call finish_lattice_star(s2, r2, m2, rho2, total2, ierr, msg)
    if (ierr /= 0) then
      errmsg = '2qs: '//trim(msg)
      return
    end if
    ! Equal K: star 2's own K is discarded (§9.8).
    s1%a = k1
    s2%a = k1
    h = lattice_h(nnopt, s1%n, rns)
    s1%h = h
    s2%h = h
    if (talk()) then
      write(*, *) '2qs: maxn: ', kmax1, kmax2, ' spacing: ', real(s, sp)
      write(*, *) '2qs: particles in star 1, star 2: ', s1%n, s2%n
      write(*, *) '2qs: M2, R2 = ', real(m2, sp), real(r2, sp), ' H=', real(h, sp)
      write(*, *) '2qs: TOTAL MASSES WERE', real(total1, sp), real(total2, sp), &
           ' changing to ', real(amns, sp), real(m2, sp)
    end if
    call start_corotating('2qs', s1, s2)
  end subroutine setup2qs

  !> Lattice masses renormalised to mtot (positions about the star centre), rho = 0.
  subroutine finish_lattice_star(s, radius, mtot, rhotab, total, ierr, errmsg)
    type(star_t),     intent(inout) :: s
    real(dp),         intent(in)    :: radius, mtot, rhotab(:)
    real(dp),         intent(out)   :: total
    integer,          intent(out)   :: ierr
    character(len=*), intent(out)   :: errmsg
    allocate(s%m(s%n), s%h(s%n), s%a(s%n), s%rho(s%n))
    s%h = 0; s%a = 0; s%rho = 0
    call lattice_masses(s%x, s%y, s%z, radius, mtot, rhotab, s%m, total, ierr, errmsg)
  end subroutine finish_lattice_star

  !> SETUP2QM: Monte Carlo stars of equal particle masses: star 1 with N particles and R,
  !> star 2 with n2 = INT(q N) within R2 (continuing the ran1 sequence), A = K of star 1.
  !> h: OPTHP2 on star 1 alone, OPTHP3 on star 2 alone (B9, sane).
  subroutine setup2qm(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    real(dp), allocatable :: rho1(:), rho2(:)
    real(dp) :: k1, k2, m2, r2
    integer :: idum, n2, ntries
    character(len=256) :: msg
    call unequal_stars('2qm', m2, r2, n2, rho1, k1, rho2, k2, ierr, errmsg)
    if (ierr /= 0) return

    idum = seed_setup
    call mc_place(n_input, rns, rho1, idum, s1%x, s1%y, s1%z, ntries, ierr, msg)
    if (ierr /= 0) then
      errmsg = '2qm: star 1: '//trim(msg)
      return
    end if
    s1%n = n_input
    call mc_place(n2, r2, rho2, idum, s2%x, s2%y, s2%z, ntries, ierr, msg)
    if (ierr /= 0) then
      errmsg = '2qm: star 2: '//trim(msg)
      return
    end if
    s2%n = n2
    allocate(s1%m(s1%n), s1%h(s1%n), s1%a(s1%n), s1%rho(s1%n))
    allocate(s2%m(n2), s2%h(n2), s2%a(n2), s2%rho(n2))
    s1%m = amns / real(s1%n, dp)
    s2%m = m2 / real(n2, dp)
    s1%a = k1
    s2%a = k1
    s1%rho = 0
    s2%rho = 0
    if (talk()) then
      write(*, *) '2qm: particles in star 1, star 2: ', s1%n, n2
      write(*, *) '2qm: M2, R2 = ', real(m2, sp), real(r2, sp)
    end if
    call recentre(s1)
    call recentre(s2)
    ! B9: each star's h from its own particles, before the stars are placed.
    call opthp2_guess(s1%n, s1%x, s1%y, s1%z, nnopt, gam, amns, rns, s1%h, ierr, errmsg, &
         verbose=talk())
    if (ierr /= 0) then
      errmsg = '2qm: '//trim(errmsg)
      return
    end if
    call h_passes(s1, opthp2_passes, 'OPTHP2')
    call opthp3(s2, m2, r2, ierr, errmsg)
    if (ierr /= 0) return
    call start_corotating('2qm', s1, s2)
  end subroutine setup2qm

  !> OPTHP3 (spec §9.4, sane form of B9): h of the secondary (mass m2, radius r2, positions
  !> about its centre) from its own number density rho2(r) n2/M2 (the OPTHP2 formula with
  !> M2, R2), then 5 (NENE, ADJUST) passes over the secondary alone.
  subroutine opthp3(s2, m2, r2, ierr, errmsg)
    type(star_t),     intent(inout) :: s2
    real(dp),         intent(in)    :: m2, r2
    integer,          intent(out)   :: ierr
    character(len=*), intent(out)   :: errmsg
    call opthp2_guess(s2%n, s2%x, s2%y, s2%z, nnopt, gam, m2, r2, s2%h, ierr, errmsg)
    if (ierr /= 0) then
      errmsg = 'OPTHP3: '//trim(errmsg)
      return
    end if
    call h_passes(s2, opthp3_passes, 'OPTHP3')
  end subroutine opthp3

  !> SETUP2QR: star 1 from pos.sph, star 2 from pos2.sph (B10, B12 sane).
  subroutine setup2qr(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    real(dp) :: qfile
    call check_sep0('2qr', ierr, errmsg)
    if (ierr /= 0) return
    call read_pair('2qr', s1, s2, ierr, errmsg)
    if (ierr /= 0) return
    call warn_count('2qr', s1%n)
    qfile = sum(s2%m) / sum(s1%m)
    if (talk()) then
      write(*, '(a,es15.7,a,es15.7)') ' 2qr: q = M2/M1 from the files =', qfile, '  QDAR =', qdar
      if (abs(qfile - qdar) > 1.0e-3_dp * qfile) write(*, '(a)') &
           ' 2qr: WARNING: QDAR differs from the file masses; the file masses are used'
    end if
    call start_corotating('2qr', s1, s2)
  end subroutine setup2qr

  !> The &INPUT values the polytrope setups need; the message names the field.
  subroutine check_star_inputs(who, ierr, errmsg)
    character(len=*), intent(in)  :: who
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    ierr = 1
    if (n_input < 1) then
      write(errmsg, '(a,i0,a)') who//': &INPUT N = ', n_input, ' must be >= 1'
    else if (nnopt < 1) then
      write(errmsg, '(a,i0,a)') who//': &INPUT NNOPT = ', nnopt, ' must be >= 1'
    else if (.not. (amns > 0)) then
      write(errmsg, '(a,es12.5,a)') who//': &INPUT AMNS =', amns, ' must be > 0'
    else if (.not. (rns > 0)) then
      write(errmsg, '(a,es12.5,a)') who//': &INPUT RNS =', rns, ' must be > 0'
    else
      ierr = 0
      errmsg = ''
    end if
  end subroutine check_star_inputs

  ! ------------------------------------------------------------------------------------------
  ! Irrotational binaries (spec §9.9)
  ! ------------------------------------------------------------------------------------------

  !> Stretch a star (about its centre) by the axis ratios ax; x0 keeps the stretched x of its
  !> particles, then of its point masses.
  pure subroutine deform(s, ax, x0)
    type(star_t), intent(inout) :: s
    real(dp),     intent(in)    :: ax(3)
    real(dp), allocatable, intent(out) :: x0(:)
    integer :: k
    s%x = s%x * ax(1)
    s%y = s%y * ax(2)
    s%z = s%z * ax(3)
    do k = 1, s%nptm
      s%ptm(2:4, k) = s%ptm(2:4, k) * ax
    end do
    x0 = s%x
    if (s%nptm > 0) x0 = [x0, s%ptm(2, 1:s%nptm)]
  end subroutine deform

  !> SETUP2I1: two copies of the centred pos.sph star, both stretched by axes1.sph; star 1
  !> at +SEP0/2 (B27), star 2 at -SEP0/2.
  subroutine setup2i1(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    real(dp) :: ax(3)
    real(dp), allocatable :: x01(:), x02(:)
    call check_sep0('2i1', ierr, errmsg)
    if (ierr /= 0) return
    call read_star('pos.sph', '2i1', s1, ierr, errmsg)
    if (ierr /= 0) return
    call read_axes('axes1.sph', '2i1', ax, ierr, errmsg)
    if (ierr /= 0) return
    call recentre(s1)
    s2 = s1
    call deform(s1, ax, x01)
    call deform(s2, ax, x02)
    call place_on_x('2i1', s1, s2, +1.0_dp)
    call adopt_binary(s1, s2)
    call irrotational_start('2i1', ax, ax, s1, s2, x01, x02)
  end subroutine setup2i1

  !> SETUP2IQ: star 1 from pos.sph stretched by axes1.sph, star 2 from pos2.sph stretched by
  !> axes2.sph; star 1 at -q SEP0/(1+q), star 2 at +SEP0/(1+q) (q from the file masses).
  subroutine setup2iq(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    real(dp) :: ax1(3), ax2(3)
    real(dp), allocatable :: x01(:), x02(:)
    call check_sep0('2iq', ierr, errmsg)
    if (ierr /= 0) return
    call read_pair('2iq', s1, s2, ierr, errmsg)
    if (ierr /= 0) return
    call read_axes('axes1.sph', '2iq', ax1, ierr, errmsg)
    if (ierr /= 0) return
    call read_axes('axes2.sph', '2iq', ax2, ierr, errmsg)
    if (ierr /= 0) return
    call warn_count('2iq', s1%n)
    call recentre(s1)
    call recentre(s2)
    call deform(s1, ax1, x01)
    call deform(s2, ax2, x02)
    call place_on_x('2iq', s1, s2, -1.0_dp)
    call adopt_binary(s1, s2)
    call irrotational_start('2iq', ax1, ax2, s1, s2, x01, x02)
  end subroutine setup2iq

  !> The common end of 2i1 / 2iq (spec §9.9 steps 1-4) on the placed binary in the state:
  !> h passes, fresh lists (B8), RHOS, Omega^2 from one VDOTS with NRELAX = 2, NAV = 0,
  !> TRELAX = 1000 at v = 0, then the irrotational velocities and LFSTART.
  !> x01, x02: stretched x of star 1's, star 2's particles and then point masses before the
  !> shift (deform); ax1, ax2: axes of star 1, star 2; s1, s2 the placed stars.
  subroutine irrotational_start(who, ax1, ax2, s1, s2, x01, x02)
    character(len=*), intent(in) :: who
    real(dp),         intent(in) :: ax1(3), ax2(3)
    type(star_t),     intent(in) :: s1, s2
    real(dp),         intent(in) :: x01(:), x02(:)
    integer :: pass, nav_in, i, k
    real(dp) :: trelax_in, om, f(2), c1(2), c2(2)

    do pass = 1, irr_passes
      call nene(.false., h_passes=.true.)
      call adjust()
      if (talk()) write(*, '(1x,a,a,i3,a,2es16.8)') who, ': pass', pass, ' HPMIN, HPMAX=', &
           minval(hp(1:npart)), maxval(hp(1:npart))
    end do
    if (ngradh == 1) then
      ! the grad-h solve (h, rho and the psi of the force) of the run's formulation
      call nene_rhos(.not. quiet)
    else
      call nene(.not. quiet)   ! B8: lists of the adjusted h
      call rhos()
    end if
    ! NINTVAR = 2 with stars of A (LFSTART turns A into u later): the pressure A rho^GAM for
    ! the Omega estimate, the one the conversion keeps (RHOS read A as u)
    if (nintvar == 2 .and. .not. stars_hold_u) por2(1:npart) = a(1:npart) * &
         rho(1:npart)**(gam - 2.0_dp)

    vx(1:npart) = 0
    vy(1:npart) = 0
    vz(1:npart) = 0
    if (talk() .and. nrelax /= 0) write(*, '(1x,a,a,i0,a)') who, ': sph.input NRELAX=', &
         nrelax, ' replaced by 0 (irrotational runs are dynamical)'
    nav_in = nav
    trelax_in = trelax
    nav = 0
    nrelax = 2
    trelax = trelax_omega
    call vdots()
    nav = nav_in
    nrelax = 0
    trelax = trelax_in
    om = sqrt(max(omega2, 0.0_dp))
    if (talk()) write(*, '(1x,a,a,es16.8)') who, ': Omega=', om

    ! v_x = Omega y (F a1^2 - 1), v_y = Omega (x - F a2^2 x0), F = 2/(a1^2 + a2^2), for the
    ! particles and the point masses of each star
    f = [2.0_dp / (ax1(1)**2 + ax1(2)**2), 2.0_dp / (ax2(1)**2 + ax2(2)**2)]
    c1 = f * [ax1(1)**2, ax2(1)**2]
    c2 = f * [ax1(2)**2, ax2(2)**2]
    do i = 1, nleft
      vx(i) = om * y(i) * (c1(1) - 1.0_dp)
      vy(i) = om * (x(i) - c2(1) * x01(i))
      vz(i) = 0
    end do
    do i = nleft + 1, npart
      vx(i) = om * y(i) * (c1(2) - 1.0_dp)
      vy(i) = om * (x(i) - c2(2) * x02(i - nleft))
      vz(i) = 0
    end do
    do k = 1, s1%nptm + s2%nptm
      if (k <= s1%nptm) then
        ptm_vx(k) = om * ptm_y(k) * (c1(1) - 1.0_dp)
        ptm_vy(k) = om * (ptm_x(k) - c2(1) * x01(s1%n + k))
      else
        ptm_vx(k) = om * ptm_y(k) * (c1(2) - 1.0_dp)
        ptm_vy(k) = om * (ptm_x(k) - c2(2) * x02(s2%n + k - s1%nptm))
      end if
      ptm_vz(k) = 0
    end do
    omega2 = 0
    call lfstart(a_is_entropic=.not. stars_hold_u)
  end subroutine irrotational_start

  ! ------------------------------------------------------------------------------------------
  ! Hyperbolic encounters (spec §9.10)
  ! ------------------------------------------------------------------------------------------

  !> SETUPHYP1: two copies of the pos.sph star on a hyperbolic orbit.
  subroutine setuphyp1(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    call read_star('pos.sph', 'hy1', s1, ierr, errmsg)
    if (ierr /= 0) return
    s2 = s1
    call hyperbolic_start('hy1', s1, s2, ierr, errmsg)
  end subroutine setuphyp1

  !> SETUPHYPQ: pos.sph (star 1) and pos2.sph (star 2) on a hyperbolic orbit; QDAR becomes
  !> M2/M1 of the files.
  subroutine setuphypq(ierr, errmsg)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    type(star_t) :: s1, s2
    call read_pair('hyq', s1, s2, ierr, errmsg)
    if (ierr /= 0) return
    qdar = sum(s2%m) / sum(s1%m)
    if (talk()) write(*, '(a,es15.7)') ' hyq: QDAR = M2/M1 from the files =', qdar
    call hyperbolic_start('hyq', s1, s2, ierr, errmsg)
  end subroutine setuphypq

  !> Both stars centred, then displaced along the diagonal (1,1,1)/sqrt3 to separation SEP0
  !> with the COM at the origin (star 1 on the negative side), and given the relative velocity
  !> V (radial + transverse along (-1,-1,2)/sqrt6) shared by momentum: v1 = V M2/MT,
  !> v2 = -V M1/MT. Then LFSTART.
  subroutine hyperbolic_start(who, s1, s2, ierr, errmsg)
    character(len=*), intent(in)    :: who
    type(star_t),     intent(inout) :: s1, s2
    integer,          intent(out)   :: ierr
    character(len=*), intent(out)   :: errmsg
    real(dp) :: m1, m2, mt, c(3), b, vperi, rmin, v0, vt, vr, vrel(3), rd, f1, f2
    real(dp), parameter :: s3 = 1.7320508075688772935_dp, s6 = 2.4494897427831780982_dp
    integer :: n1, n

    call recentre(s1)
    call recentre(s2)
    call star_com(s1, m1, c)
    call star_com(s2, m2, c)
    mt = m1 + m2
    if (e0 >= 0) then
      call kepler_start(who, s1, s2, m1, m2, vt, vr, ierr, errmsg)
      if (ierr /= 0) return
    else
      call hyperbolic_orbit(mt, rp, vpeak, sep0, b, vperi, rmin, v0, vt, vr, ierr, errmsg)
      if (ierr /= 0) then
        errmsg = who//': '//trim(errmsg)
        return
      end if
    end if
    vrel = [vr / s3 - vt / s6, vr / s3 - vt / s6, vr / s3 + 2.0_dp * vt / s6]
    if (talk() .and. e0 < 0) then
      write(*, *) 'Impact Parameter: ', real(b, sp)
      write(*, *) 'Rmin and check: ', real(rmin, sp), real(rp, sp)
      write(*, *) 'v(rmin): ', real(vperi, sp), '  v(sep0) ', real(v0, sp)
      write(*, *) 'Initial velocity-transverse,radial'
      write(*, *) 'vt=: ', real(vt, sp), ' vr=: ', real(vr, sp), ' theta= ', &
           real(atan2(vt, vr) * 180.0_dp / acos(-1.0_dp), sp)
      write(*, *) 'v0= ', real(vrel, sp), ' vr= ', real(vr, sp), ' vmag= ', real(norm2(vrel), sp)
    end if
    f1 = m2 / mt
    f2 = m1 / mt
    rd = sep0 / s3
    call shift_star(s1, [-rd * f1, -rd * f1, -rd * f1])
    call shift_star(s2, [rd * f2, rd * f2, rd * f2])
    call adopt_binary(s1, s2)
    n1 = nleft
    n = npart
    vx(1:n1) = vrel(1) * f1; vy(1:n1) = vrel(2) * f1; vz(1:n1) = vrel(3) * f1
    vx(n1+1:n) = -vrel(1) * f2; vy(n1+1:n) = -vrel(2) * f2; vz(n1+1:n) = -vrel(3) * f2
    ! the stars' point masses (pos.phys) move with their star
    ptm_vx(1:s1%nptm) = vrel(1) * f1; ptm_vy(1:s1%nptm) = vrel(2) * f1
    ptm_vz(1:s1%nptm) = vrel(3) * f1
    ptm_vx(s1%nptm+1:nptm) = -vrel(1) * f2; ptm_vy(s1%nptm+1:nptm) = -vrel(2) * f2
    ptm_vz(s1%nptm+1:nptm) = -vrel(3) * f2
    if (talk()) write(*, '(1x,a,a,i0,a,i0)') who, ': NLEFT= ', n1, '   N= ', n
    call lfstart(a_is_entropic=.not. stars_hold_u)
  end subroutine hyperbolic_start

  !> The start of an encounter on the Kepler orbit of RP and E0 (E0 >= 0): SEP0 becomes the
  !> separation it starts at (encounter_separation; the dumps' header then holds it), and the
  !> transverse and radial (approaching) relative speeds vt, vr there (kepler_orbit). The
  !> log gives the orbit, why it starts where it does and the point-mass time to periastron.
  subroutine kepler_start(who, s1, s2, m1, m2, vt, vr, ierr, errmsg)
    character(len=*), intent(in)  :: who
    type(star_t),     intent(in)  :: s1, s2
    real(dp),         intent(in)  :: m1, m2
    real(dp),         intent(out) :: vt, vr
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    real(dp) :: r1, r2, r0, v0, tperi, tide
    character(len=12) :: how
    r1 = star_radius(s1)
    r2 = star_radius(s2)
    vt = 0; vr = 0
    call encounter_separation(m1, m2, r1, r2, rp, e0, sep0, r0, how, ierr, errmsg)
    if (ierr /= 0) then
      errmsg = who//': '//trim(errmsg)
      return
    end if
    sep0 = r0
    call kepler_orbit(m1 + m2, rp, e0, r0, v0, vt, vr, tperi)
    if (.not. talk()) return
    write(*, '(1x,a,a,es14.6,a,es14.6,a,es14.6,a,es14.6)') who, ': Kepler orbit E0=', e0, &
         ' RP=', rp, '  star radii', r1, ',', r2
    if (e0 < 1) then
      write(*, '(1x,a,a,es14.6,a,es14.6)') who, ': bound, semi-major axis', &
           rp / (1.0_dp - e0), '  apocentre', rp * (1.0_dp + e0) / max(1.0_dp - e0, tiny(e0))
    else
      write(*, '(1x,a,a,es14.6)') who, ': speed at infinity', sqrt((m1 + m2) * (e0 - 1) / rp)
    end if
    ! the tidal acceleration across each star in units of its surface gravity, at the start
    tide = max(2.0_dp * m2 * r1**3 / (m1 * r0**3), 2.0_dp * m1 * r2**3 / (m2 * r0**3))
    write(*, '(1x,a,a,es14.6,a,a,a,es10.3,a)') who, ': SEP0=', r0, ' (', trim(how), &
         '; tide/surface gravity', tide, ')'
    write(*, '(1x,a,a,es14.6,a,es14.6,a,es14.6,a,es14.6)') who, ': v=', v0, ' vt=', vt, &
         ' vr=', -vr, '  point-mass periastron at t=', tperi
  end subroutine kepler_start

end module setups_binary
