!> point_masses: softened point masses (StarSmasher's core particles, MCO and HCO), that
!> interact with the gas and with each other by gravity alone.
!>
!> A point mass c of mass m_c and softening length h_c acts on gas particle i with the potential
!> m_c phi(r_ic, h_c) of the run's kernel (gravity_short%softened_pair: the potential of a
!> unit mass spread as the kernel of smoothing length h_c; -1/r beyond 2 h_c), and feels the
!> reaction, so momentum is conserved to round-off; two point masses use phi(r, max(h_c, h_d)).
!> The pair sums run over every gas particle on every rank (N x NPTMASS terms: negligible next
!> to the self-gravity), so the results are the same bits on any rank count.
!> GRPOT of the gas includes the point masses, ptm_pot is the potential at each point mass
!> (gas and the other point masses), and the potential energy of the whole system is
!> W = sum_i m_i GRPOT_i/2 + sum_c m_c ptm_pot_c/2 (history_io).
!> Motion: kick-drift-kick with the gas (NGRADH = 1, module integrator); while relaxing a point
!> mass stays at rest where the setup put it (NRELAX = 1: the star's centre, where CMADJ keeps
!> the gas's centre of mass; NRELAX = 2: CMADJ moves it with its star, module relaxation), and
!> at TRELOFF it gets the rigid rotation of the gas (driver).
!> Their state (nptm, ptm_*) is in module state; saved in the physics record of the dumps
!> (dump_io): m, x, y, z, vx, vy, vz, h, ax, ay, az.
!> Run-time parameters: MCO, HCO (the setup of INAME 'erg' makes the point mass), NKERNEL.
module point_masses
  use kinds, only: dp
  use state, only: npart, x, y, z, am, gx, gy, gz, grpot, nptm, ptm_m, ptm_x, ptm_y, ptm_z, &
       ptm_vx, ptm_vy, ptm_vz, ptm_h, ptm_ax, ptm_ay, ptm_az, ptm_pot
  use gravity_short, only: softened_pair
  implicit none
  private

  public :: point_mass_gravity, point_mass_energy

contains

  !> Add the point masses' gravity to GX, GY, GZ, GRPOT of the gas and set their own
  !> accelerations and potentials (module header).
  subroutine point_mass_gravity()
    integer :: c, d, i
    real(dp) :: dx, dy, dz, r, phi, dphi, f, axc, ayc, azc, potc, hcd
    do c = 1, nptm
      axc = 0; ayc = 0; azc = 0; potc = 0
      do i = 1, npart
        dx = x(i) - ptm_x(c); dy = y(i) - ptm_y(c); dz = z(i) - ptm_z(c)
        r = sqrt(dx*dx + dy*dy + dz*dz)
        call softened_pair(r, ptm_h(c), phi, dphi)
        grpot(i) = grpot(i) + ptm_m(c) * phi
        potc = potc + am(i) * phi
        if (r > 0) then
          f = dphi / r               ! the force along r_i - r_c per unit mass product
          gx(i) = gx(i) - ptm_m(c) * f * dx
          gy(i) = gy(i) - ptm_m(c) * f * dy
          gz(i) = gz(i) - ptm_m(c) * f * dz
          axc = axc + am(i) * f * dx
          ayc = ayc + am(i) * f * dy
          azc = azc + am(i) * f * dz
        end if
      end do
      do d = 1, nptm
        if (d == c) cycle
        dx = ptm_x(d) - ptm_x(c); dy = ptm_y(d) - ptm_y(c); dz = ptm_z(d) - ptm_z(c)
        r = sqrt(dx*dx + dy*dy + dz*dz)
        hcd = max(ptm_h(c), ptm_h(d))
        call softened_pair(r, hcd, phi, dphi)
        potc = potc + ptm_m(d) * phi
        if (r > 0) then
          f = dphi / r
          axc = axc + ptm_m(d) * f * dx
          ayc = ayc + ptm_m(d) * f * dy
          azc = azc + ptm_m(d) * f * dz
        end if
      end do
      ptm_ax(c) = axc; ptm_ay(c) = ayc; ptm_az(c) = azc
      ptm_pot(c) = potc
    end do
  end subroutine point_mass_gravity

  !> sum_c m_c ptm_pot_c / 2 and the kinetic energy sum_c m_c v_c^2 / 2 of velocities
  !> v - dth a (the synchronised velocity of ENOUT, dth = dt/2 for the KDK between iterations).
  subroutine point_mass_energy(dth, wpot, ekin)
    real(dp), intent(in) :: dth
    real(dp), intent(out) :: wpot, ekin
    integer :: c
    wpot = 0
    ekin = 0
    do c = 1, nptm
      wpot = wpot + 0.5_dp * ptm_m(c) * ptm_pot(c)
      ekin = ekin + 0.5_dp * ptm_m(c) * ((ptm_vx(c) - dth * ptm_ax(c))**2 + &
           (ptm_vy(c) - dth * ptm_ay(c))**2 + (ptm_vz(c) - dth * ptm_az(c))**2)
    end do
  end subroutine point_mass_energy

end module point_masses
