!> relaxation: the relaxation drag RELAX and the centre-of-mass fix CMADJ (spec §8.4, §8.5).
!>
!> NRELAX = 1 (single star): a <- a - v/TRELAX; CMADJ moves star 1's centre of mass
!> to the origin. NRELAX = 2 (corotating binary): Omega^2 from the mean net
!> x-forces of both stars, a += -v/TRELAX + Omega^2 (x, y, 0); CMADJ holds the
!> separation at SEP0 along x with the system's centre of mass at the origin.
!> Run-time parameters: NRELAX, TRELAX, SEP0.
module relaxation
  use kinds, only: dp
  use params, only: nrelax, trelax, sep0, quiet
  use state, only: npart, nleft, x, y, z, vx, vy, vz, vxdot, vydot, vzdot, gx, am, omega2
  use parallel, only: is_root, abort_run
  implicit none
  private
  public :: relax, cmadj

contains

  !> Mass and centre of mass of particles i1..i2.
  pure subroutine star_com(i1, i2, mass, cx, cy, cz)
    integer, intent(in) :: i1, i2
    real(dp), intent(out) :: mass, cx, cy, cz
    mass = sum(am(i1:i2))
    cx = sum(am(i1:i2) * x(i1:i2)) / mass
    cy = sum(am(i1:i2) * y(i1:i2)) / mass
    cz = sum(am(i1:i2) * z(i1:i2)) / mass
  end subroutine star_com

  !> RELAX (spec §8.5), called by VDOTS after gravity.
  subroutine relax()
    real(dp) :: m1, m2, xcm1, xcm2, gcm1, gcm2, fcm1, fcm2, tinv
    integer :: n2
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
      m1 = sum(am(1:nleft)); m2 = sum(am(n2:npart))
      xcm1 = sum(am(1:nleft) * x(1:nleft)) / m1
      gcm1 = sum(am(1:nleft) * gx(1:nleft)) / m1
      fcm1 = sum(am(1:nleft) * vxdot(1:nleft)) / m1
      xcm2 = sum(am(n2:npart) * x(n2:npart)) / m2
      gcm2 = sum(am(n2:npart) * gx(n2:npart)) / m2
      fcm2 = sum(am(n2:npart) * vxdot(n2:npart)) / m2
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
    call star_com(1, nleft, m1, c1x, c1y, c1z)
    if (nrelax == 1) then
      x(1:nleft) = x(1:nleft) - c1x
      y(1:nleft) = y(1:nleft) - c1y
      z(1:nleft) = z(1:nleft) - c1z
      if (is_root() .and. .not. quiet) write(*, '(a,3es17.8)') ' CMADJ: Star 1:', -c1x, -c1y, -c1z
    else if (nrelax == 2) then
      if (nleft < 1 .or. nleft >= npart) call abort_run('CMADJ: NRELAX=2 needs a binary ' &
           //'(1 <= NLEFT < N); use NRELAX=1 for a single star', 2)
      call star_com(nleft + 1, npart, m2, c2x, c2y, c2z)
      s1x = -c1x - m2 * sep0 / (m1 + m2)
      s2x = -c2x + m1 * sep0 / (m1 + m2)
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
