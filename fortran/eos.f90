!> eos: the equation of state of a run, chosen once per run by NEOS and NINTVAR.
!>
!> NINTVAR = 1 (StarCrash): the particle variable A is the entropic variable, P = A rho^GAM
!> (module density keeps its lines, so those runs keep their bits).
!> NINTVAR = 2 (StarSmasher's name): A holds the specific internal energy u, evolved by the
!> energy equation of the variational formulation (module forces), and
!>   NEOS = 0: P = (GAM - 1) rho u, c^2 = GAM (GAM - 1) u;
!>   NEOS = 1: ideal gas + radiation (StarSmasher's NEOS = 1; Kippenhahn, Weigert & Weiss 2012,
!>             sect. 13.2), fully ionised, with the mean molecular weight mu_i of each
!>             particle (state%molweight):
!>               P = rho k T/(mu m_u) + a T^4/3,   u = (3/2) k T/(mu m_u) + a T^4/rho,
!>             T from (rho, u) per particle, c^2 = Gamma_1 P/rho with
!>               Gamma_1 = beta + (4 - 3 beta)^2 (gamma - 1)/(beta + 12 (gamma - 1)(1 - beta)),
!>             beta = P_gas/P, gamma = 5/3 (Cox & Giuli 1968, eq. 9.110; KWW eq. 13.21).
!> Code units: G = 1, mass MUNIT [g], length RUNIT [cm] (StarSmasher's names), so the specific
!> energy unit is G MUNIT/RUNIT and the pressure unit G MUNIT^2/RUNIT^4; k/m_u and a become
!> the code constants gas_constant and radiation_constant below (CODATA 2018 values).
!> The temperature inversions solve f(T) = c1 T + c2 T^4 - q = 0 (q = u or P): f is increasing
!> and convex, so Newton's method started right of the root (at min(q/c1, (q/c2)^(1/4)))
!> decreases monotonically to it: it cannot overshoot, diverge or give a NaN for q > 0.
!> The entropy inversion (the stellar-profile setup) is Newton in ln T inside a bisection
!> bracket. Failures return a negative temperature, and the callers stop with the particle.
!> Run-time parameters: NEOS, NINTVAR, GAM, MUNIT, RUNIT.
module eos
  use kinds, only: dp
  use params, only: neos, nintvar, gam, munit, runit
  use buffers, only: sized_buffer
  implicit none
  private

  real(dp), parameter, public :: grav_cgs = 6.67430e-8_dp        !< G [cm^3 g^-1 s^-2]
  real(dp), parameter, public :: boltzmann_cgs = 1.380649e-16_dp !< k [erg/K]
  real(dp), parameter, public :: amu_cgs = 1.66053906660e-24_dp  !< m_u [g]
  real(dp), parameter, public :: arad_cgs = 7.565733250e-15_dp   !< a = 4 sigma/c [erg cm^-3 K^-4]
  real(dp), parameter :: gamma_gas = 5.0_dp / 3.0_dp             !< monatomic ideal gas

  !> c (per particle) for NINTVAR = 2, set with POR2 by density%pressure_factors
  real(dp), allocatable, public :: csound(:)
  !> T [K] of the particles for NEOS = 1 (pressure_factors)
  real(dp), allocatable, public :: temperature(:)

  public :: gas_constant, radiation_constant, energy_unit, pressure_unit, time_unit, &
       mean_molecular_weight, temperature_from_u, temperature_from_p, temperature_from_s, &
       gas_rad_pressure, gas_rad_energy, gas_rad_entropy, gamma1, thermal_factors, &
       energy_from_entropic_a, entropic_sound_speed, sound_speeds

contains

  !> Specific energy unit G MUNIT/RUNIT [erg/g].
  pure real(dp) function energy_unit()
    energy_unit = grav_cgs * munit / runit
  end function energy_unit

  !> Pressure unit G MUNIT^2/RUNIT^4 [erg/cm^3].
  pure real(dp) function pressure_unit()
    pressure_unit = grav_cgs * munit**2 / runit**4
  end function pressure_unit

  !> Time unit sqrt(RUNIT^3/(G MUNIT)) [s].
  pure real(dp) function time_unit()
    time_unit = sqrt(runit**3 / (grav_cgs * munit))
  end function time_unit

  !> k/m_u in code units of specific energy per kelvin.
  pure real(dp) function gas_constant()
    gas_constant = boltzmann_cgs / (amu_cgs * energy_unit())
  end function gas_constant

  !> a in code units of pressure per kelvin^4.
  pure real(dp) function radiation_constant()
    radiation_constant = arad_cgs / pressure_unit()
  end function radiation_constant

  !> Fully ionised mean molecular weight 1/(2X + 3Y/4 + Z/2) (KWW eq. 4.30, A/Z = 2 for metals).
  elemental real(dp) function mean_molecular_weight(xh, yhe, zmet) result(mu)
    real(dp), intent(in) :: xh, yhe, zmet
    mu = 1.0_dp / (2.0_dp * xh + 0.75_dp * yhe + 0.5_dp * zmet)
  end function mean_molecular_weight

  !> The positive root of c1 T + c2 T^4 = q (c1 > 0, c2 >= 0, q > 0) by Newton from the right
  !> (see the module header); -1 when q <= 0 or the arguments are not finite.
  elemental real(dp) function convex_root(c1, c2, q) result(tk)
    real(dp), intent(in) :: c1, c2, q
    integer :: it
    real(dp) :: f, df, step
    tk = -1
    if (.not. (q > 0 .and. c1 > 0 .and. c2 >= 0 .and. q < huge(q) .and. c1 < huge(c1))) return
    tk = q / c1
    if (c2 > 0) tk = min(tk, sqrt(sqrt(q / c2)))
    do it = 1, 200
      f = c1 * tk + c2 * tk**4 - q
      df = c1 + 4.0_dp * c2 * tk**3
      step = f / df
      if (step <= 0) exit               ! at (or, by round-off, just left of) the root
      tk = tk - step
      if (step <= 4 * epsilon(tk) * tk) exit
    end do
  end function convex_root

  !> T [K] from rho and u (code units) for gas + radiation of mean molecular weight mu.
  elemental real(dp) function temperature_from_u(rho, u, mu, rg, ar) result(tk)
    real(dp), intent(in) :: rho, u, mu, rg, ar   !< rg, ar: gas_constant(), radiation_constant()
    tk = -1
    if (.not. rho > 0) return
    tk = convex_root(1.5_dp * rg / mu, ar / rho, u)
  end function temperature_from_u

  !> T [K] from rho and P (code units).
  elemental real(dp) function temperature_from_p(rho, p, mu, rg, ar) result(tk)
    real(dp), intent(in) :: rho, p, mu, rg, ar
    tk = -1
    if (.not. rho > 0) return
    tk = convex_root(rho * rg / mu, ar / 3.0_dp, p)
  end function temperature_from_p

  elemental real(dp) function gas_rad_pressure(rho, tk, mu, rg, ar) result(p)
    real(dp), intent(in) :: rho, tk, mu, rg, ar
    p = rho * rg * tk / mu + ar * tk**4 / 3.0_dp
  end function gas_rad_pressure

  elemental real(dp) function gas_rad_energy(rho, tk, mu, rg, ar) result(u)
    real(dp), intent(in) :: rho, tk, mu, rg, ar
    u = 1.5_dp * rg * tk / mu + ar * tk**4 / rho
  end function gas_rad_energy

  !> Specific entropy (code units per kelvin, up to a constant of each composition):
  !> s = (k/(mu m_u)) ln(T^(3/2)/rho) + (4/3) a T^3/rho.
  elemental real(dp) function gas_rad_entropy(rho, tk, mu, rg, ar) result(s)
    real(dp), intent(in) :: rho, tk, mu, rg, ar
    s = rg / mu * (1.5_dp * log(tk) - log(rho)) + 4.0_dp * ar * tk**3 / (3.0_dp * rho)
  end function gas_rad_entropy

  !> T [K] of entropy s at density rho: Newton in ln T, safeguarded by bisection on
  !> [1e-3, 1e13] K (s increases with T); -1 outside that range.
  elemental real(dp) function temperature_from_s(rho, s, mu, rg, ar) result(tk)
    real(dp), intent(in) :: rho, s, mu, rg, ar
    integer :: it
    real(dp) :: ylo, yhi, y, f, df, ynew, e3
    tk = -1
    if (.not. rho > 0) return
    ylo = log(1.0e-3_dp); yhi = log(1.0e13_dp)
    if (entropy_gap(ylo) > 0 .or. entropy_gap(yhi) < 0) return
    y = 0.5_dp * (ylo + yhi)
    do it = 1, 300
      f = entropy_gap(y)
      if (f > 0) then
        yhi = y
      else
        ylo = y
      end if
      e3 = exp(3.0_dp * y)
      df = 1.5_dp * rg / mu + 4.0_dp * ar * e3 / rho
      ynew = y - f / df
      if (.not. (ynew > ylo .and. ynew < yhi)) ynew = 0.5_dp * (ylo + yhi)
      if (abs(ynew - y) <= 1.0e-15_dp * max(1.0_dp, abs(y))) then
        y = ynew
        exit
      end if
      y = ynew
    end do
    tk = exp(y)
  contains
    pure real(dp) function entropy_gap(yy)
      real(dp), intent(in) :: yy
      entropy_gap = rg / mu * (1.5_dp * yy - log(rho)) + 4.0_dp * ar * exp(3.0_dp * yy) / &
           (3.0_dp * rho) - s
    end function entropy_gap
  end function temperature_from_s

  !> Gamma_1 of gas + radiation (module header).
  elemental real(dp) function gamma1(rho, tk, mu, rg, ar) result(g1)
    real(dp), intent(in) :: rho, tk, mu, rg, ar
    real(dp) :: pg, beta
    pg = rho * rg * tk / mu
    beta = pg / (pg + ar * tk**4 / 3.0_dp)
    g1 = beta + (4.0_dp - 3.0_dp * beta)**2 * (gamma_gas - 1.0_dp) / &
         (beta + 12.0_dp * (gamma_gas - 1.0_dp) * (1.0_dp - beta))
  end function gamma1

  !> Adiabatic sound speed c = sqrt(GAM A rho^(GAM-1)) of the entropic variable (NINTVAR = 1).
  elemental real(dp) function entropic_sound_speed(ai, rhoi)
    real(dp), intent(in) :: ai, rhoi
    if (gam == 2.0_dp) then
      entropic_sound_speed = sqrt(gam * ai * rhoi)   ! rho^1 = rho exactly: the same bits, no pow
    else
      entropic_sound_speed = sqrt(gam * ai * rhoi**(gam - 1.0_dp))
    end if
  end function entropic_sound_speed

  !> The sound speeds of particles 1..n: entropic_sound_speed (NINTVAR = 1) or csound, set by
  !> the last thermal_factors (NINTVAR = 2).
  subroutine sound_speeds(n, a, rho, cs)
    integer, intent(in) :: n
    real(dp), intent(in) :: a(:), rho(:)
    real(dp), intent(out) :: cs(:)
    if (nintvar == 2) then
      cs(1:n) = csound(1:n)
    else
      cs(1:n) = entropic_sound_speed(a(1:n), rho(1:n))
    end if
  end subroutine sound_speeds

  !> NINTVAR = 2: POR2 = P/rho^2 and csound = c of particles 1..n from rho and u (and mu, needed
  !> for NEOS = 1 only: state%molweight, which is not allocated otherwise and then reads as
  !> absent). ibad = the first particle whose u <= 0 or whose T cannot be found (0: none).
  subroutine thermal_factors(n, rho, u, por2, ibad, mu)
    integer, intent(in) :: n
    real(dp), intent(in) :: rho(:), u(:)
    real(dp), intent(out) :: por2(:)
    integer, intent(out) :: ibad
    real(dp), intent(in), optional :: mu(:)
    integer :: i
    real(dp) :: rg, ar, p
    call sized_buffer(csound, n, exact=.true.)
    ibad = 0
    select case (neos)
    case (0)
      por2(1:n) = (gam - 1.0_dp) * u(1:n) / rho(1:n)
      csound(1:n) = sqrt(gam * (gam - 1.0_dp) * max(u(1:n), 0.0_dp))
      do i = 1, n
        if (.not. u(i) > 0) then
          ibad = i
          return
        end if
      end do
    case (1)
      if (.not. present(mu)) error stop 'eos: NEOS=1 needs the mean molecular weights'
      call sized_buffer(temperature, n, exact=.true.)
      rg = gas_constant(); ar = radiation_constant()
      temperature(1:n) = temperature_from_u(rho(1:n), u(1:n), mu(1:n), rg, ar)
      do i = 1, n
        if (.not. temperature(i) > 0) then
          ibad = i
          por2(i) = 0; csound(i) = 0
          return
        end if
        p = gas_rad_pressure(rho(i), temperature(i), mu(i), rg, ar)
        por2(i) = p / rho(i)**2
        csound(i) = sqrt(gamma1(rho(i), temperature(i), mu(i), rg, ar) * p / rho(i))
      end do
    end select
  end subroutine thermal_factors

  !> u of particles whose A is the entropic variable of a legacy setup (P = A rho^GAM at the
  !> SPH density): NEOS = 0 u = A rho^(GAM-1)/(GAM-1); NEOS = 1 the u of gas + radiation at
  !> the same rho and P. ibad and mu as in thermal_factors.
  subroutine energy_from_entropic_a(n, rho, a, ibad, mu)
    integer, intent(in) :: n
    real(dp), intent(in) :: rho(:)
    real(dp), intent(inout) :: a(:)
    integer, intent(out) :: ibad
    real(dp), intent(in), optional :: mu(:)
    integer :: i
    real(dp) :: rg, ar, tk
    ibad = 0
    if (neos == 0) then
      a(1:n) = a(1:n) * rho(1:n)**(gam - 1.0_dp) / (gam - 1.0_dp)
      return
    end if
    if (.not. present(mu)) error stop 'eos: NEOS=1 needs the mean molecular weights'
    rg = gas_constant(); ar = radiation_constant()
    do i = 1, n
      tk = temperature_from_p(rho(i), a(i) * rho(i)**gam, mu(i), rg, ar)
      if (.not. tk > 0) then
        ibad = i
        return
      end if
      a(i) = gas_rad_energy(rho(i), tk, mu(i), rg, ar)
    end do
  end subroutine energy_from_entropic_a

end module eos
