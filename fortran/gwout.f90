!> gw_output: GWOUT, the second time derivatives of the mass quadrupole for gwdata.sph
!> (spec §10.7), written by OUTPUT while NRELAX = 0.
!>
!> Over the particles with NN /= 0, in the centre-of-mass frame that ENOUT leaves in
!> VXS (synchronised velocity minus the COM velocity) and XM2 (x minus the COM), with the
!> gravity g only (the pressure enters through its virial form 2 P/rho = 2 A rho^(G-1)):
!>   I''_aa = sum m (2 v_a^2 + 2 A rho^(G-1) + 2 x_a g_a),
!>   I''_ab = sum m (2 v_a v_b + x_a g_b + x_b g_a)          (a /= b).
!> The tensor is not made traceless. One line per call, format (7E15.7):
!> t, I''xx, I''yy, I''zz, I''xy, I''yz, I''xz, and on stdout (rank 0, not quiet)
!> "Hplus= h+ Hcross= hx" with h+ = I''xx - I''yy and hx = 2 I''xy (observer on the z axis,
!> in units of G/(c^4 r)).
!> The unit is an argument (history_io owns it; avoids a circular use, as BIOUT).
!> Every rank may call it (replicated particles); only rank 0 writes.
!> Run-time parameters: GAM (QUIET for stdout).
module gw_output
  use, intrinsic :: iso_fortran_env, only: output_unit
  use kinds, only: dp
  use params, only: gam, quiet, nintvar
  use state, only: npart, t, am, a, rho, por2, nn, vxs, vys, vzs, xm2, ym2, zm2, gx, gy, gz
  use parallel, only: is_root
  use history_row, only: write_row
  implicit none
  private
  public :: gwout, gwout_values

contains

  !> The seven values of one gwdata.sph line (t first) for the current state.
  subroutine gwout_values(vals)
    real(dp), intent(out) :: vals(7)
    real(dp) :: ixx, iyy, izz, ixy, iyz, ixz, p2, m
    integer :: i
    ixx = 0; iyy = 0; izz = 0; ixy = 0; iyz = 0; ixz = 0
    do i = 1, npart
      if (nn(i) == 0) cycle
      m = am(i)
      if (nintvar == 2) then
        p2 = 2.0_dp * por2(i) * rho(i)   ! 2 P/rho
      else
        p2 = 2.0_dp * a(i) * rho(i)**(gam - 1.0_dp)
      end if
      ixx = ixx + m * (2 * vxs(i)**2 + p2 + 2 * xm2(i) * gx(i))
      iyy = iyy + m * (2 * vys(i)**2 + p2 + 2 * ym2(i) * gy(i))
      izz = izz + m * (2 * vzs(i)**2 + p2 + 2 * zm2(i) * gz(i))
      ixy = ixy + m * (2 * vxs(i) * vys(i) + xm2(i) * gy(i) + ym2(i) * gx(i))
      iyz = iyz + m * (2 * vys(i) * vzs(i) + ym2(i) * gz(i) + zm2(i) * gy(i))
      ixz = ixz + m * (2 * vxs(i) * vzs(i) + xm2(i) * gz(i) + zm2(i) * gx(i))
    end do
    vals = [t, ixx, iyy, izz, ixy, iyz, ixz]
  end subroutine gwout_values

  !> GWOUT (spec §10.7): one line on `unit` (rank 0; nothing when unit = -1) and stdout.
  subroutine gwout(unit)
    integer, intent(in) :: unit
    real(dp) :: vals(7)
    call gwout_values(vals)
    if (.not. is_root()) return
    if (.not. quiet) then
      write(output_unit, '(a,es14.6,a,es14.6)') ' Hplus=', vals(2) - vals(3), &
           ' Hcross=', 2 * vals(5)
      flush(output_unit)
    end if
    call write_row(unit, vals, '(7e15.7)')
  end subroutine gwout

end module gw_output
