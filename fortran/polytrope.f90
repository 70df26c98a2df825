!> polytrope: POLY, the Lane-Emden polytrope of the polytrope setups (spec §9.1, §11 B14).
!>
!> Solves theta'' = -2 theta'/xi - |theta|**n on a uniform grid of NR points from
!> xi = 0 to the outer radius X_s with classical RK4, and iterates X_s until the first
!> grid point with theta < 0 is the last one. It returns the density table
!> rho(t) = rho_c theta_t**n at r_t = R (t-1)/(NR-1) and the polytropic constant
!> K = 4 pi R**2 rho_c**(1-1/n) / ((n+1) X_s**2), which every setup uses as the
!> entropic variable A.
!>
!> Precision: the original integrates in float64 but takes float32 arguments
!> (n = 1/(GAM-1) evaluated in float32) and returns float32 rho and K. Here the
!> arguments and results stay float64 and nothing is rounded to float32: for the
!> reference cases (n = 1, 1.5, 3 and M = R = 1, all exact in float32) the results
!> agree with the original's to its float32 rounding (half an ulp, 2**-24 relative);
!> for a GAM that is not exact in float32 (5/3) n differs from the original's by
!> ~1e-7 relative, which is far below the setups' sampling noise.
!>
!> Run-time parameters: none (n, M, R and NR are arguments). Fixed constants of the
!> algorithm (spec §1.5): XMAX = 7 (first guess of X_s), MAXSTP = 15 passes.
module polytrope
  use kinds, only: dp, pi
  implicit none
  private
  public :: poly

  real(dp), parameter :: xmax = 7.0_dp      !< first guess of the outer radius X_s
  integer,  parameter :: maxstp = 15        !< outer-radius passes before giving up

contains

  !> POLY(n, M, R, NR, rho, K): density table and polytropic constant (spec §9.1).
  !>
  !> npoly  polytropic index n = 1/(GAM-1), > 0
  !> amass  total mass M, radius the stellar radius R (code units, G = 1)
  !> nr     table length (the setups use NRGRID = 10000), >= 3
  !> rhotab rho(t) at r_t = R (t-1)/(nr-1); rhotab(nr) = 0 (the surface)
  !> kpoly  K, with P = K rho**(1+1/n)
  !> ierr   0 on success; 1 bad argument, 2 no sign change within XMAX (n > ~3.05,
  !>        §11 B14), 3 no convergence in MAXSTP passes, 4 step too small, 5 K not finite
  pure subroutine poly(npoly, amass, radius, nr, rhotab, kpoly, ierr, errmsg)
    real(dp),         intent(in)  :: npoly, amass, radius
    integer,          intent(in)  :: nr
    real(dp),         intent(out) :: rhotab(nr)
    real(dp),         intent(out) :: kpoly
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg

    real(dp), allocatable :: theta(:), dtheta(:)
    real(dp) :: xs, rhoc
    integer  :: pass, t, tneg
    logical  :: converged
    character(len=32) :: buf

    rhotab = 0
    kpoly = 0
    ierr = 0
    errmsg = ''

    ! n = 0 would divide by zero in K (exponent 1 - 1/n); n = inf is GAM = 1.
    if (.not. (npoly > 0 .and. npoly < huge(npoly))) then
      write(buf, '(es12.5)') npoly
      ierr = 1
      errmsg = 'POLY: polytropic index n = 1/(GAM-1) = '//trim(adjustl(buf))// &
               ' must be finite and > 0 (GAM > 1)'
      return
    end if
    if (.not. (amass > 0 .and. radius > 0)) then
      ierr = 1
      errmsg = 'POLY: the stellar mass (AMNS) and radius (RNS) must be > 0'
      return
    end if
    if (nr < 3) then
      ierr = 1
      errmsg = 'POLY: the table length NR must be >= 3'
      return
    end if

    allocate(theta(nr), dtheta(nr))
    xs = xmax
    converged = .false.
    do pass = 1, maxstp
      call integrate(npoly, xs, nr, theta, dtheta, ierr)
      if (ierr /= 0) then
        errmsg = 'POLY: RK4 step size not significant (x + h = x); NR too large'
        ierr = 4
        return
      end if
      ! First grid point t >= 2 with theta < 0.
      tneg = 0
      do t = 2, nr
        if (theta(t) < 0) then
          tneg = t
          exit
        end if
      end do
      if (tneg == 0) then
        ! §11 B14: the original then reads one entry past its table.
        write(buf, '(f8.4)') npoly
        ierr = 2
        errmsg = 'POLY: no surface (theta < 0) found within xi = 7 for n = '// &
                 trim(adjustl(buf))//'; n must be below ~3.05 (GAM above ~1.33)'
        return
      end if
      if (tneg == nr) then
        converged = .true.
        exit
      end if
      ! Shrink the grid so that it ends on the first negative point; the iteration
      ! stops when only the last point lies past the true zero xi_1.
      xs = real(tneg - 1, dp) * xs / real(nr - 1, dp)
    end do
    if (.not. converged) then
      ierr = 3
      errmsg = 'POLY: NO CONVERGENCE of the outer radius in 15 passes'
      return
    end if

    ! Both rho_c and K use X_s, the last grid point, just past the true zero (§9.1).
    theta(nr) = 0
    rhoc = xs * amass / (4.0_dp * pi * abs(dtheta(nr)) * radius**3)
    kpoly = 4.0_dp * pi * radius**2 * rhoc**(1.0_dp - 1.0_dp / npoly) / &
            ((npoly + 1.0_dp) * xs**2)
    if (.not. (kpoly > 0 .and. kpoly < huge(kpoly))) then
      write(buf, '(es12.5)') npoly
      ierr = 5
      errmsg = 'POLY: K is not a finite number for n = '//trim(adjustl(buf))
      kpoly = 0
      return
    end if
    do t = 1, nr
      rhotab(t) = rhoc * theta(t)**npoly
    end do
  end subroutine poly

  !> Integrate Lane-Emden on xi_t = (t-1) xs/(nr-1): theta(1) = 1, theta'(1) = 0,
  !> the series at xi = dr for point 2, then nr-2 RK4 steps of size dr (spec §9.1).
  pure subroutine integrate(npoly, xs, nr, theta, dtheta, ierr)
    real(dp), intent(in)  :: npoly, xs
    integer,  intent(in)  :: nr
    real(dp), intent(out) :: theta(nr), dtheta(nr)
    integer,  intent(out) :: ierr
    real(dp) :: dr, xi, y(2), k1(2), k2(2), k3(2), k4(2)
    integer  :: t

    ierr = 0
    dr = xs / real(nr - 1, dp)
    theta(1) = 1
    dtheta(1) = 0
    ! Series about the centre avoids the 2 theta'/xi singularity at xi = 0.
    theta(2) = 1 - dr**2 / 6 + npoly * dr**4 / 120
    dtheta(2) = -dr / 3 + npoly * dr**3 / 30
    y = [theta(2), dtheta(2)]
    do t = 3, nr
      xi = real(t - 2, dp) * dr
      if (.not. (xi + dr > xi)) then
        ierr = 1
        return
      end if
      k1 = rhs(xi, y)
      k2 = rhs(xi + 0.5_dp * dr, y + 0.5_dp * dr * k1)
      k3 = rhs(xi + 0.5_dp * dr, y + 0.5_dp * dr * k2)
      k4 = rhs(xi + dr, y + dr * k3)
      y = y + (dr / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
      theta(t) = y(1)
      dtheta(t) = y(2)
    end do

  contains

    !> Lane-Emden as a first-order system; |theta|**n keeps it defined past the zero.
    pure function rhs(xx, yy) result(f)
      real(dp), intent(in) :: xx, yy(2)
      real(dp) :: f(2)
      f(1) = yy(2)
      f(2) = -2 * yy(2) / xx - abs(yy(1))**npoly
    end function rhs
  end subroutine integrate

end module polytrope
