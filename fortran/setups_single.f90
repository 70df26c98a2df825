!> setups_single: particle placement of the single-star setups SETUP1ES and SETUP1EM
!> and the initial smoothing-length guess of OPTHP2 (spec §9.3, §9.5, §9.6, §11 B15-B17).
!>
!> * 1es: a jittered FCC lattice of spacing s = RNS/(N/12)**0.333 cut at r < RNS,
!>   masses from the POLY density, renormalised to AMNS, the centre of mass removed,
!>   one h = RNS (NNOPT/(4N))**0.3333 for all (spec §9.6; the odd exponents, the
!>   FCC lattice and the ~0.49 N count are reproduced on purpose, B16).
!> * 1em: rejection (Monte Carlo) sampling of the POLY density, equal masses AMNS/N,
!>   the centre of mass removed, and the OPTHP2 initial h guess (spec §9.5).
!> * OPTHP2 guess: h_i = 0.9 C (NNOPT/n_i)**(1/3) RNS with C = (3/(32 pi))**(1/3) and
!>   n_i the polytrope number density at r_i (spec §9.3; exponent 1/3 and the extra
!>   RNS factor of the code are kept, B17). The 10 (NENE, ADJUST) passes that follow
!>   belong to the caller.
!>
!> Sane deviations (§11 B15): every density-table index is clamped to 1..NRGRID, and
!> OPTHP2 replaces a zero table density (the surface point, or r >= RNS after the
!> centre-of-mass shift) by the last positive table density, so every h is finite.
!>
!> Precision: the original works in float32; this module works in float64. RAN1
!> values are the original's float32 values exactly, so the lattice jitter and the
!> Monte Carlo coordinates (-1 + 2 ran1, exact in float64) match the original's to
!> float32 rounding; only a point within ~1e-7 relative of an acceptance or table
!> boundary could be decided differently.
!>
!> The lattice (lattice_place, lattice_masses, lattice_h) and the Monte Carlo
!> (mc_place) are separate so the binary setups (setups_binary) can reuse them: a
!> lattice of another radius with the same spacing and Monte Carlo of another radius,
!> both continuing the caller's ran1 sequence.
!>
!> Run-time parameters (arguments, from &INPUT): N (requested count), NNOPT, GAM,
!> AMNS, RNS. Fixed constants (spec Appendix A): seed -2391, NRGRID = 10000,
!> MAXTRY = 10**7, 0.333 / 0.3333 / 1.23 / 0.001 s (lattice), 0.9 and C (OPTHP2).
module setups_single
  use kinds, only: dp, sp, pi
  use params, only: nrgrid
  use polytrope, only: poly
  use random, only: ran1
  implicit none
  private

  public :: setup1es_particles, setup1em_particles, single_star_into, opthp2_guess
  public :: polytrope_table, lattice_spacing, lattice_place, lattice_masses
  public :: lattice_count_1es, mc_try, mc_place, table_index, subtract_com, lattice_h

  integer,  parameter, public :: seed_setup = -2391       !< IDUM of every setup (§9.2)
  integer,  parameter, public :: maxtry = 10000000        !< Monte Carlo try limit (§9.5)
  real(dp), parameter :: spacing_exp = 0.333_dp           !< s = R/(N/12)**0.333 (B16)
  real(dp), parameter :: h_exp = 0.3333_dp                !< 1es h exponent (B16)
  real(dp), parameter :: lattice_range = 1.23_dp          !< k_max = INT(1.23 R/s)
  real(dp), parameter :: jitter_frac = 0.001_dp           !< jitter amplitude / s
  real(dp), parameter :: opthp_factor = 0.9_dp            !< OPTHP2 safety factor

contains

  ! ------------------------------------------------------------------------------
  ! Small reusable pieces
  ! ------------------------------------------------------------------------------

  !> Density-table index 1 + INT((r/R)(NR-1)) of the lower grid point, clamped to
  !> 1..NR (§9.1; the clamp is the sane fix of §11 B15 for r > R).
  elemental integer function table_index(r, radius, nr) result(it)
    real(dp), intent(in) :: r, radius
    integer,  intent(in) :: nr
    real(dp) :: u
    u = (r / radius) * real(nr - 1, dp)
    if (u >= real(nr - 1, dp)) then
      it = nr
    else if (u > 0) then
      it = 1 + int(u)
    else
      it = 1
    end if
  end function table_index

  !> POLY for n = 1/(GAM-1), M = amass, R = radius on NRGRID points, with GAM checked
  !> first so the message names the namelist field. `who` prefixes the message.
  subroutine polytrope_table(who, gam, amass, radius, rhotab, kpoly, ierr, errmsg)
    character(len=*),      intent(in)  :: who
    real(dp),              intent(in)  :: gam, amass, radius
    real(dp), allocatable, intent(out) :: rhotab(:)
    real(dp),              intent(out) :: kpoly
    integer,               intent(out) :: ierr
    character(len=*),      intent(out) :: errmsg
    character(len=256) :: msg

    allocate(rhotab(nrgrid))
    rhotab = 0
    kpoly = 0
    ierr = 0
    errmsg = ''
    if (.not. (gam > 1 .and. gam < huge(gam))) then
      ierr = 1
      write(msg, '(a,es12.5,a)') ': &INPUT GAM =', gam, ' must be > 1 (n = 1/(GAM-1))'
      errmsg = who//trim(msg)
      return
    end if
    call poly(1.0_dp / (gam - 1.0_dp), amass, radius, nrgrid, rhotab, kpoly, ierr, msg)
    if (ierr /= 0) errmsg = who//': '//trim(msg)
  end subroutine polytrope_table

  !> Lattice spacing s = R/(N/12)**0.333 of the 1es family (§9.6, B16).
  pure real(dp) function lattice_spacing(nreq, radius) result(s)
    integer,  intent(in) :: nreq
    real(dp), intent(in) :: radius
    s = radius / (real(nreq, dp) / 12.0_dp)**spacing_exp
  end function lattice_spacing

  !> The common smoothing length h = R (NNOPT/(4 np))**0.3333 of the lattice setups
  !> (§9.6; 2cs, 2qs use it with the star-1 count, B16).
  pure real(dp) function lattice_h(nnopt, np, radius) result(h)
    integer,  intent(in) :: nnopt, np
    real(dp), intent(in) :: radius
    h = radius * (real(nnopt, dp) / (4.0_dp * real(np, dp)))**h_exp
  end function lattice_h

  !> Jittered FCC lattice of spacing s, cut at |p| < radius (§9.6).
  !>
  !> Lattice vectors (units of s): a = (1,0,0), b = (1/2, sqrt(3)/2, 0),
  !> c = (1/2, 1/sqrt(12), sqrt(2/3)); k (outer), l, m (inner) run over
  !> -kmax..kmax with kmax = INT(1.23 radius/s). Every lattice point gets the jitter
  !> 0.001 s (-1 + 2 ran1) on x, y, z in that order (three ran1 calls, kept or not),
  !> so the sequence continues in the caller's idum. Positions are about the origin.
  subroutine lattice_place(s, radius, idum, np, x, y, z, kmax, ierr, errmsg)
    real(dp),              intent(in)    :: s, radius
    integer,               intent(inout) :: idum
    integer,               intent(out)   :: np
    real(dp), allocatable, intent(out)   :: x(:), y(:), z(:)
    integer,               intent(out)   :: kmax
    integer,               intent(out)   :: ierr
    character(len=*),      intent(out)   :: errmsg
    real(dp), allocatable :: xb(:), yb(:), zb(:)
    real(dp) :: delta, px, py, pz, reach, cap
    integer  :: k, l, m, nbound

    np = 0
    kmax = 0
    ierr = 0
    errmsg = ''
    if (.not. (s > 0 .and. radius > 0)) then
      ierr = 1
      errmsg = 'lattice: the spacing and the radius must be > 0'
      allocate(x(0), y(0), z(0))
      return
    end if
    if (lattice_range * radius / s > 0.25_dp * real(huge(k), dp)) then
      ierr = 1
      errmsg = 'lattice: too many lattice points (radius/spacing too large)'
      allocate(x(0), y(0), z(0))
      return
    end if
    kmax = int(lattice_range * radius / s)
    delta = jitter_frac * s

    ! Upper bound on the kept count: the Wigner-Seitz cells (volume s**3/sqrt(2),
    ! circumradius s/sqrt(2)) of the kept points are disjoint and lie inside the
    ! ball of radius radius + sqrt(3) delta + s/sqrt(2).
    reach = (radius + sqrt(3.0_dp) * delta + s / sqrt(2.0_dp)) / s
    cap = sqrt(2.0_dp) * (4.0_dp * pi / 3.0_dp) * reach**3 + 1
    cap = min(cap, real((2 * kmax + 1), dp)**3)
    if (cap > real(huge(k), dp)) then
      ierr = 1
      errmsg = 'lattice: too many lattice points for int32 particle indices'
      allocate(x(0), y(0), z(0))
      return
    end if
    nbound = int(cap)
    allocate(xb(nbound), yb(nbound), zb(nbound))

    do k = -kmax, kmax
      do l = -kmax, kmax
        do m = -kmax, kmax
          px = s * (real(k, dp) + 0.5_dp * real(l, dp) + 0.5_dp * real(m, dp))
          py = s * (0.5_dp * sqrt(3.0_dp) * real(l, dp) + real(m, dp) / sqrt(12.0_dp))
          pz = s * sqrt(2.0_dp / 3.0_dp) * real(m, dp)
          px = px + delta * (-1.0_dp + 2.0_dp * ran1(idum))
          py = py + delta * (-1.0_dp + 2.0_dp * ran1(idum))
          pz = pz + delta * (-1.0_dp + 2.0_dp * ran1(idum))
          if (sqrt(px * px + py * py + pz * pz) < radius) then
            np = np + 1
            xb(np) = px
            yb(np) = py
            zb(np) = pz
          end if
        end do
      end do
    end do
    allocate(x(np), y(np), z(np))
    x = xb(1:np)
    y = yb(1:np)
    z = zb(1:np)
  end subroutine lattice_place

  !> Lattice masses m_i = (4 pi R**3/(3 N)) rho(r_i), renormalised to total mtot
  !> (§9.6). Positions are about the star's centre; r_i > R is clamped (B15).
  !> total_before is the sum before renormalisation (printed by the setups).
  pure subroutine lattice_masses(x, y, z, radius, mtot, rhotab, am, total_before, ierr, errmsg)
    real(dp),         intent(in)  :: x(:), y(:), z(:)
    real(dp),         intent(in)  :: radius, mtot
    real(dp),         intent(in)  :: rhotab(:)
    real(dp),         intent(out) :: am(:)
    real(dp),         intent(out) :: total_before
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    real(dp) :: vol
    integer  :: i, nr

    ierr = 0
    errmsg = ''
    nr = size(rhotab)
    vol = 4.0_dp * pi * radius**3 / (3.0_dp * real(size(x), dp))
    do i = 1, size(x)
      am(i) = vol * rhotab(table_index(sqrt(x(i)**2 + y(i)**2 + z(i)**2), radius, nr))
    end do
    total_before = sum(am)
    if (.not. (total_before > 0)) then
      ierr = 1
      errmsg = 'lattice: total particle mass is zero (no particle inside the star)'
      return
    end if
    am = am * (mtot / total_before)
  end subroutine lattice_masses

  !> Subtract the mass-weighted centre of mass from the positions.
  pure subroutine subtract_com(x, y, z, am)
    real(dp), intent(inout) :: x(:), y(:), z(:)
    real(dp), intent(in)    :: am(:)
    real(dp) :: mt
    mt = sum(am)
    if (.not. (mt > 0)) return
    x = x - sum(am * x) / mt
    y = y - sum(am * y) / mt
    z = z - sum(am * z) / mt
  end subroutine subtract_com

  !> One Monte Carlo try in the unit sphere (§9.5): x, y, z = -1 + 2 ran1 (three
  !> calls); if r < 1 a fourth call draws rho_try = rho(1) ran1, and the point is
  !> accepted when rho_try < rho(1 + INT(r (NR-1))).
  subroutine mc_try(idum, rhotab, accepted, px, py, pz)
    integer,  intent(inout) :: idum
    real(dp), intent(in)    :: rhotab(:)
    logical,  intent(out)   :: accepted
    real(dp), intent(out)   :: px, py, pz
    real(dp) :: r, rhoex, rhotry

    accepted = .false.
    px = -1.0_dp + 2.0_dp * ran1(idum)
    py = -1.0_dp + 2.0_dp * ran1(idum)
    pz = -1.0_dp + 2.0_dp * ran1(idum)
    r = sqrt(px * px + py * py + pz * pz)
    if (r < 1.0_dp) then
      rhoex = rhotab(table_index(r, 1.0_dp, size(rhotab)))
      rhotry = rhotab(1) * ran1(idum)
      accepted = rhotry < rhoex
    end if
  end subroutine mc_try

  !> Monte Carlo placement of nwant points with the density profile rhotab, scaled to
  !> `radius`, continuing the caller's ran1 sequence (§9.5). ntries returns the tries
  !> used; more than MAXTRY is an error ("NOT ENOUGH PARTICLES").
  subroutine mc_place(nwant, radius, rhotab, idum, x, y, z, ntries, ierr, errmsg)
    integer,               intent(in)    :: nwant
    real(dp),              intent(in)    :: radius
    real(dp),              intent(in)    :: rhotab(:)
    integer,               intent(inout) :: idum
    real(dp), allocatable, intent(out)   :: x(:), y(:), z(:)
    integer,               intent(out)   :: ntries
    integer,               intent(out)   :: ierr
    character(len=*),      intent(out)   :: errmsg
    real(dp) :: px, py, pz
    logical  :: ok
    integer  :: nacc

    ierr = 0
    errmsg = ''
    ntries = 0
    allocate(x(max(nwant, 0)), y(max(nwant, 0)), z(max(nwant, 0)))
    if (nwant <= 0) return
    if (.not. (rhotab(1) > 0)) then
      ierr = 1
      errmsg = 'Monte Carlo: the central density is not positive'
      return
    end if
    nacc = 0
    do while (nacc < nwant)
      if (ntries >= maxtry) then
        ierr = 2
        write(errmsg, '(a,i0,a,i0,a)') 'NOT ENOUGH PARTICLES: ', nacc, ' of ', nwant, &
             ' accepted in 10**7 tries'
        return
      end if
      ntries = ntries + 1
      call mc_try(idum, rhotab, ok, px, py, pz)
      if (ok) then
        nacc = nacc + 1
        x(nacc) = px * radius
        y(nacc) = py * radius
        z(nacc) = pz * radius
      end if
    end do
  end subroutine mc_place

  !> Check the &INPUT values a single-star setup uses; the message names the field.
  subroutine check_single_inputs(who, nreq, nnopt, amns, rns, ierr, errmsg)
    character(len=*), intent(in)  :: who
    integer,          intent(in)  :: nreq, nnopt
    real(dp),         intent(in)  :: amns, rns
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    ierr = 1
    if (nreq < 1) then
      write(errmsg, '(a,i0,a)') who//': &INPUT N = ', nreq, ' must be >= 1'
    else if (nnopt < 1) then
      write(errmsg, '(a,i0,a)') who//': &INPUT NNOPT = ', nnopt, ' must be >= 1'
    else if (.not. (amns > 0 .and. amns < huge(amns))) then
      write(errmsg, '(a,es12.5,a)') who//': &INPUT AMNS =', amns, ' must be > 0'
    else if (.not. (rns > 0 .and. rns < huge(rns))) then
      write(errmsg, '(a,es12.5,a)') who//': &INPUT RNS =', rns, ' must be > 0'
    else
      ierr = 0
      errmsg = ''
    end if
  end subroutine check_single_inputs

  !> Number of particles SETUP1ES keeps for a requested N and radius RNS (the count
  !> does not depend on GAM or AMNS); -1 for N < 1 or RNS <= 0. Restarts ran1.
  integer function lattice_count_1es(nreq, rns) result(np)
    integer,  intent(in) :: nreq
    real(dp), intent(in) :: rns
    real(dp), allocatable :: x(:), y(:), z(:)
    integer :: idum, kmax, ierr
    character(len=256) :: msg
    np = -1
    if (nreq < 1 .or. .not. (rns > 0)) return
    idum = seed_setup
    call lattice_place(lattice_spacing(nreq, rns), rns, idum, np, x, y, z, kmax, ierr, msg)
    if (ierr /= 0) np = -1
  end function lattice_count_1es

  ! ------------------------------------------------------------------------------
  ! The setups
  ! ------------------------------------------------------------------------------

  !> SETUP1ES particle placement (§9.6): np particles with positions (COM at the
  !> origin), masses (total AMNS), the common h and A = K. nreq is the &INPUT N;
  !> np ~ 0.49 nreq. verbose prints the original's setup messages (§10.11).
  subroutine setup1es_particles(nreq, nnopt, gam, amns, rns, np, x, y, z, am, hp, a, &
                                ierr, errmsg, verbose)
    integer,               intent(in)  :: nreq, nnopt
    real(dp),              intent(in)  :: gam, amns, rns
    integer,               intent(out) :: np
    real(dp), allocatable, intent(out) :: x(:), y(:), z(:), am(:), hp(:), a(:)
    integer,               intent(out) :: ierr
    character(len=*),      intent(out) :: errmsg
    logical, optional,     intent(in)  :: verbose
    real(dp), allocatable :: rhotab(:)
    real(dp) :: kpoly, s, total, h
    integer  :: idum, kmax
    logical  :: talk
    character(len=256) :: msg

    talk = .false.
    if (present(verbose)) talk = verbose
    np = 0
    allocate(x(0), y(0), z(0), am(0), hp(0), a(0))
    call check_single_inputs('1es', nreq, nnopt, amns, rns, ierr, errmsg)
    if (ierr /= 0) return
    call polytrope_table('1es', gam, amns, rns, rhotab, kpoly, ierr, errmsg)
    if (ierr /= 0) return

    idum = seed_setup
    s = lattice_spacing(nreq, rns)
    call lattice_place(s, rns, idum, np, x, y, z, kmax, ierr, msg)
    if (ierr /= 0) then
      errmsg = '1es: '//trim(msg)
      return
    end if
    if (talk) then
      write(*, *) '1es: maxn: ', kmax, ' spacing: ', real(s, sp)
      write(*, *) 'number of particles within rns: ', np
    end if

    deallocate(am, hp, a)
    allocate(am(np), hp(np), a(np))
    call lattice_masses(x, y, z, rns, amns, rhotab, am, total, ierr, msg)
    if (ierr /= 0) then
      errmsg = '1es: '//trim(msg)
      return
    end if
    if (talk) then
      write(*, *) '1es: TOTAL MASS WAS', real(total, sp), ' changing to ', real(amns, sp)
      write(*, *) '1es: MINIMUM PARTICLE MASS=', real(minval(am), sp)
      write(*, *) '1es: MAXIMUM PARTICLE MASS=', real(maxval(am), sp)
    end if
    a = kpoly
    call subtract_com(x, y, z, am)
    h = lattice_h(nnopt, np, rns)
    hp = h
    if (talk) write(*, *) '1es: H=', real(h, sp)
  end subroutine setup1es_particles

  !> SETUP1EM particle placement (§9.5): nreq equal-mass particles (total AMNS),
  !> COM at the origin, A = K, and hp = the OPTHP2 initial guess (before the
  !> caller's NENE/ADJUST passes). verbose prints the original's messages.
  subroutine setup1em_particles(nreq, nnopt, gam, amns, rns, np, x, y, z, am, hp, a, &
                                ierr, errmsg, verbose)
    integer,               intent(in)  :: nreq, nnopt
    real(dp),              intent(in)  :: gam, amns, rns
    integer,               intent(out) :: np
    real(dp), allocatable, intent(out) :: x(:), y(:), z(:), am(:), hp(:), a(:)
    integer,               intent(out) :: ierr
    character(len=*),      intent(out) :: errmsg
    logical, optional,     intent(in)  :: verbose
    real(dp), allocatable :: rhotab(:)
    real(dp) :: kpoly, total
    integer  :: idum, ntries
    logical  :: talk
    character(len=256) :: msg

    talk = .false.
    if (present(verbose)) talk = verbose
    np = 0
    allocate(x(0), y(0), z(0), am(0), hp(0), a(0))
    call check_single_inputs('1em', nreq, nnopt, amns, rns, ierr, errmsg)
    if (ierr /= 0) return
    call polytrope_table('1em', gam, amns, rns, rhotab, kpoly, ierr, errmsg)
    if (ierr /= 0) return

    idum = seed_setup
    call mc_place(nreq, rns, rhotab, idum, x, y, z, ntries, ierr, msg)
    if (ierr /= 0) then
      errmsg = '1em: '//trim(msg)
      if (talk) write(*, *) '1em: ', trim(msg)
      return
    end if
    np = nreq

    deallocate(am, hp, a)
    allocate(am(np), hp(np), a(np))
    ! Equal masses; the original then renormalises by AMNS/sum (a no-op up to
    ! rounding) and prints the sum.
    am = amns / real(np, dp)
    total = sum(am)
    am = am * (amns / total)
    if (talk) write(*, *) '1em: TOTAL MASS WAS', real(total, sp), ' changing to ', &
                          real(amns, sp)
    a = kpoly
    call subtract_com(x, y, z, am)
    call opthp2_guess(np, x, y, z, nnopt, gam, amns, rns, hp, ierr, errmsg, verbose=talk)
  end subroutine setup1em_particles

  !> SETUP1ES (code '1es') or SETUP1EM ('1em') particles in the first np entries of
  !> nmax-long arrays, zero beyond np (the f2py entry points sc_setup1es, sc_setup1em).
  !> np > nmax is the original's "Reached nmax" error (ierr = 10, np = 0).
  subroutine single_star_into(code, nreq, nnopt, gam, amns, rns, nmax, np, x, y, z, am, hp, &
                              a, ierr, errmsg)
    character(len=3), intent(in)  :: code
    integer,          intent(in)  :: nreq, nnopt, nmax
    real(dp),         intent(in)  :: gam, amns, rns
    integer,          intent(out) :: np
    real(dp),         intent(out) :: x(nmax), y(nmax), z(nmax), am(nmax), hp(nmax), a(nmax)
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    real(dp), allocatable :: xs(:), ys(:), zs(:), ams(:), hps(:), as(:)
    if (code == '1es') then
      call setup1es_particles(nreq, nnopt, gam, amns, rns, np, xs, ys, zs, ams, hps, as, &
                              ierr, errmsg)
    else
      call setup1em_particles(nreq, nnopt, gam, amns, rns, np, xs, ys, zs, ams, hps, as, &
                              ierr, errmsg)
    end if
    x = 0; y = 0; z = 0; am = 0; hp = 0; a = 0
    if (ierr /= 0) then
      np = 0
    else if (np > nmax) then
      write(errmsg, '(a,a,i0,a,i0)') code, ': Reached nmax: ', np, ' particles > nmax = ', nmax
      ierr = 10
      np = 0
    else
      x(1:np) = xs; y(1:np) = ys; z(1:np) = zs
      am(1:np) = ams; hp(1:np) = hps; a(1:np) = as
    end if
  end subroutine single_star_into

  !> OPTHP2 initial guess (§9.3): for all n particles (positions about the star's
  !> centre) h_i = 0.9 C (NNOPT/n_i)**(1/3) RNS, with n_i = rho(r_i) n/AMNS from POLY
  !> for (GAM, AMNS, RNS) and C = (3/(32 pi))**(1/3). A zero table density (r at or
  !> past the surface) is replaced by the last positive one (B15), so h is finite.
  subroutine opthp2_guess(n, x, y, z, nnopt, gam, amns, rns, hp, ierr, errmsg, verbose)
    integer,           intent(in)  :: n
    real(dp),          intent(in)  :: x(n), y(n), z(n)
    integer,           intent(in)  :: nnopt
    real(dp),          intent(in)  :: gam, amns, rns
    real(dp),          intent(out) :: hp(n)
    integer,           intent(out) :: ierr
    character(len=*),  intent(out) :: errmsg
    logical, optional, intent(in)  :: verbose
    real(dp), allocatable :: rhotab(:)
    real(dp) :: kpoly, c, rhofloor, rhoi, ndens
    integer  :: i, t

    hp = 0
    if (present(verbose)) then
      if (verbose) write(*, *) 'OPTHP2: INITIALIZING HP...'
    end if
    call check_single_inputs('OPTHP2', max(n, 1), nnopt, amns, rns, ierr, errmsg)
    if (ierr /= 0) return
    call polytrope_table('OPTHP2', gam, amns, rns, rhotab, kpoly, ierr, errmsg)
    if (ierr /= 0) return

    rhofloor = 0
    do t = size(rhotab), 1, -1
      if (rhotab(t) > 0) then
        rhofloor = rhotab(t)
        exit
      end if
    end do
    c = (3.0_dp / (32.0_dp * pi))**(1.0_dp / 3.0_dp)
    do i = 1, n
      rhoi = rhotab(table_index(sqrt(x(i)**2 + y(i)**2 + z(i)**2), rns, size(rhotab)))
      if (.not. (rhoi > 0)) rhoi = rhofloor
      ndens = rhoi * real(n, dp) / amns
      hp(i) = opthp_factor * c * (real(nnopt, dp) / ndens)**(1.0_dp / 3.0_dp) * rns
    end do
  end subroutine opthp2_guess

end module setups_single
