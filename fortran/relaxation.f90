!> relaxation: the relaxation drag RELAX and the centre-of-mass fix CMADJ (spec §8.4, §8.5).
!>
!> NRELAX = 1 (single star): a <- a - v/TRELAX; CMADJ moves star 1's centre of mass
!> to the origin. NRELAX = 2 (corotating binary): Omega^2 from the mean net
!> x-forces of both stars, a += -v/TRELAX + Omega^2 (x, y, 0); CMADJ holds the
!> separation at SEP0 along x with the system's centre of mass at the origin.
!> Run-time parameters: NRELAX, TRELAX, SEP0.
!>
!> Point masses (module point_masses; the cores of relaxed MESA stars) belong to the star whose
!> gas centre of mass is nearer (point_mass_stars: no dump field needed). With NRELAX = 2 a
!> star's mass, centre of mass and net force include its point masses, which CMADJ moves with
!> the star's gas; they are otherwise at rest while relaxing (module integrator).
module relaxation
  use kinds, only: dp
  use params, only: nrelax, trelax, sep0, quiet
  use state, only: npart, nleft, x, y, z, vx, vy, vz, vxdot, vydot, vzdot, gx, am, omega2, &
       nptm, ptm_m, ptm_x, ptm_y, ptm_z, ptm_ax
  use parallel, only: is_root, abort_run
  implicit none
  private
  public :: relax, cmadj

contains

  !> Mass and centre of mass of particles i1..i2.
  pure subroutine gas_com(i1, i2, mass, cx, cy, cz)
    integer, intent(in) :: i1, i2
    real(dp), intent(out) :: mass, cx, cy, cz
    mass = sum(am(i1:i2))
    cx = sum(am(i1:i2) * x(i1:i2)) / mass
    cy = sum(am(i1:i2) * y(i1:i2)) / mass
    cz = sum(am(i1:i2) * z(i1:i2)) / mass
  end subroutine gas_com

  !> The star of every point mass (1: particles 1..NLEFT, 2: the others): the one whose gas
  !> centre of mass is nearer; 1 for a single star. Found once per RELAX or CMADJ, before any
  !> moves.
  function point_mass_stars() result(owner)
    integer :: owner(nptm)
    real(dp) :: m1, c1(3), m2, c2(3), p(3)
    integer :: c
    owner = 1
    if (nptm == 0 .or. nleft < 1 .or. nleft >= npart) return
    call gas_com(1, nleft, m1, c1(1), c1(2), c1(3))
    call gas_com(nleft + 1, npart, m2, c2(1), c2(2), c2(3))
    do c = 1, nptm
      p = [ptm_x(c), ptm_y(c), ptm_z(c)]
      if (sum((p - c2)**2) < sum((p - c1)**2)) owner(c) = 2
    end do
  end function point_mass_stars

  !> sum m f over star k (1: particles i1..i2 = 1..NLEFT, 2: the others), its point masses
  !> (owner, point_mass_stars) included: gas values f_gas(i1:i2), point-mass values f_ptm.
  !> Without point masses exactly sum(am(i1:i2) * f_gas(i1:i2)).
  pure real(dp) function star_sum(k, i1, i2, owner, f_gas, f_ptm)
    integer, intent(in) :: k, i1, i2, owner(:)
    real(dp), intent(in) :: f_gas(:), f_ptm(:)
    integer :: c
    star_sum = sum(am(i1:i2) * f_gas(i1:i2))
    do c = 1, nptm
      if (owner(c) == k) star_sum = star_sum + ptm_m(c) * f_ptm(c)
    end do
  end function star_sum

  !> Mass of star k with its point masses.
  pure real(dp) function star_mass(k, i1, i2, owner)
    integer, intent(in) :: k, i1, i2, owner(:)
    integer :: c
    star_mass = sum(am(i1:i2))
    do c = 1, nptm
      if (owner(c) == k) star_mass = star_mass + ptm_m(c)
    end do
  end function star_mass

  !> Mass and centre of mass of star k with its point masses; without point masses exactly
  !> gas_com.
  pure subroutine star_com(k, i1, i2, owner, mass, cx, cy, cz)
    integer, intent(in) :: k, i1, i2, owner(:)
    real(dp), intent(out) :: mass, cx, cy, cz
    mass = star_mass(k, i1, i2, owner)
    cx = star_sum(k, i1, i2, owner, x, ptm_x) / mass
    cy = star_sum(k, i1, i2, owner, y, ptm_y) / mass
    cz = star_sum(k, i1, i2, owner, z, ptm_z) / mass
  end subroutine star_com

  !> CMADJ's shifts (d1 of star 1, d2 of star 2) applied to the point masses of each star.
  subroutine shift_point_masses(owner, d1, d2)
    integer, intent(in) :: owner(:)
    real(dp), intent(in) :: d1(3), d2(3)
    integer :: c
    do c = 1, nptm
      if (owner(c) == 1) then
        ptm_x(c) = ptm_x(c) + d1(1); ptm_y(c) = ptm_y(c) + d1(2); ptm_z(c) = ptm_z(c) + d1(3)
      else
        ptm_x(c) = ptm_x(c) + d2(1); ptm_y(c) = ptm_y(c) + d2(2); ptm_z(c) = ptm_z(c) + d2(3)
      end if
    end do
  end subroutine shift_point_masses

  !> RELAX (spec §8.5), called by VDOTS after gravity.
  subroutine relax()
    real(dp) :: m1, m2, xcm1, xcm2, gcm1, gcm2, fcm1, fcm2, tinv
    integer :: n2
    integer, allocatable :: owner(:)
    tinv = 1.0_dp / trelax
    select case (nrelax)
    case (1)
      vxdot(1:npart) = vxdot(1:npart) - vx(1:npart) * tinv
      vydot(1:npart) = vydot(1:npart) - vy(1:npart) * tinv
      vzdot(1:npart) = vzdot(1:npart) - vz(1:npart) * tinv
    case (2)
      if (nleft < 1 .or. nleft >= npart) call abort_run('RELAX: NRELAX=2 needs a binary ' &
           //'(1 <= NLEFT < N); use NRELAX=1 for a single star', 2)
      n2 = nleft + 1
      ! each star's centre, gravity and net force, its point masses included (their
      ! acceleration is gravity alone)
      owner = point_mass_stars()
      m1 = star_mass(1, 1, nleft, owner); m2 = star_mass(2, n2, npart, owner)
      xcm1 = star_sum(1, 1, nleft, owner, x, ptm_x) / m1
      gcm1 = star_sum(1, 1, nleft, owner, gx, ptm_ax) / m1
      fcm1 = star_sum(1, 1, nleft, owner, vxdot, ptm_ax) / m1
      xcm2 = star_sum(2, n2, npart, owner, x, ptm_x) / m2
      gcm2 = star_sum(2, n2, npart, owner, gx, ptm_ax) / m2
      fcm2 = star_sum(2, n2, npart, owner, vxdot, ptm_ax) / m2
      if (is_root() .and. .not. quiet) then
        write(*, '(a,2es16.8)') ' CDRAG: GCM/XCM=', abs(gcm1 / xcm1), abs(gcm2 / xcm2)
        write(*, '(a,2es16.8)') ' CDRAG: FCM/XCM=', abs(fcm1 / xcm1), abs(fcm2 / xcm2)
      end if
      omega2 = 0.5_dp * (abs(fcm1 / xcm1) + abs(fcm2 / xcm2))
      vxdot(1:npart) = vxdot(1:npart) - vx(1:npart) * tinv + omega2 * x(1:npart)
      vydot(1:npart) = vydot(1:npart) - vy(1:npart) * tinv + omega2 * y(1:npart)
      vzdot(1:npart) = vzdot(1:npart) - vz(1:npart) * tinv
    case default
      call abort_run('RELAX: NRELAX UNKNOWN', 2)
    end select
  end subroutine relax

  !> CMADJ (spec §8.4), called by ADVANCE while relaxing.
  subroutine cmadj()
    real(dp) :: m1, c1x, c1y, c1z, m2, c2x, c2y, c2z, s1x, s2x
    integer, allocatable :: owner(:)
    if (nrelax == 1) then
      ! the gas alone: a single star's point mass is held at its centre
      call gas_com(1, nleft, m1, c1x, c1y, c1z)
      x(1:nleft) = x(1:nleft) - c1x
      y(1:nleft) = y(1:nleft) - c1y
      z(1:nleft) = z(1:nleft) - c1z
      if (is_root() .and. .not. quiet) write(*, '(a,3es17.8)') ' CMADJ: Star 1:', -c1x, -c1y, -c1z
    else if (nrelax == 2) then
      if (nleft < 1 .or. nleft >= npart) call abort_run('CMADJ: NRELAX=2 needs a binary ' &
           //'(1 <= NLEFT < N); use NRELAX=1 for a single star', 2)
      owner = point_mass_stars()
      call star_com(1, 1, nleft, owner, m1, c1x, c1y, c1z)
      call star_com(2, nleft + 1, npart, owner, m2, c2x, c2y, c2z)
      s1x = -c1x - m2 * sep0 / (m1 + m2)
      s2x = -c2x + m1 * sep0 / (m1 + m2)
      call shift_point_masses(owner, [s1x, -c1y, -c1z], [s2x, -c2y, -c2z])
      x(1:nleft) = x(1:nleft) + s1x
      y(1:nleft) = y(1:nleft) - c1y
      z(1:nleft) = z(1:nleft) - c1z
      x(nleft+1:npart) = x(nleft+1:npart) + s2x
      y(nleft+1:npart) = y(nleft+1:npart) - c2y
      z(nleft+1:npart) = z(nleft+1:npart) - c2z
      if (is_root() .and. .not. quiet) then
        write(*, '(a,3es17.8)') ' CMADJ: Star 1:', s1x, -c1y, -c1z
        write(*, '(a,3es17.8)') ' CMADJ: Star 2:', s2x, -c2y, -c2z
      end if
    end if
  end subroutine cmadj

end module relaxation
