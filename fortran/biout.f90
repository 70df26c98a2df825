!> binary_output: BIOUT, the binary diagnostics of biout.sph (spec §10.3), written by OUTPUT
!> while NRELAX = 0.
!>
!> Per star s (1..NLEFT and NLEFT+1..N): the centre of mass C_s, the largest distance R_max,s
!> of one of its particles from C_s and the angle BU_s of that particle seen from C_s in the
!> x-y plane; the separation r12 = |C1 - C2| and the orbital angle alpha of C2 - C1.
!> One line per call, format (7E14.6): t, r12, alpha, R_max1, R_max2, BU1, BU2, and on
!> stdout "BIOUT: r=..., Rl=..., Rr=..." (rank 0, not quiet).
!>
!> Sane deviations (spec §11 B20; README "Differences"):
!> * local scratch variables (the original overwrote the namelist variable RP);
!> * alpha = atan2(dy, dx) in (-pi, pi] (the orbital phase; the original atan(dy/dx) lost the
!>   quadrant and divided by zero at dx = 0);
!> * BU is the orientation of the bulge axis, an angle modulo pi: atan2 folded into
!>   (-pi/2, pi/2], which equals the original atan(dy/dx) wherever that was defined (BU2 keeps
!>   the original's minus sign);
!> * a single star (NLEFT = N) writes 0 in the star-2 columns and r12 = alpha = 0 (the
!>   original divided by a zero mass);
!> * sums in float64; |value| < 1e-99 is written as 0 so the E14.6 field keeps its 'E'.
!>
!> Every rank may call BIOUT (replicated particles, no communication); only rank 0 writes.
!> Run-time parameters: none (QUIET for stdout).
module binary_output
  use, intrinsic :: iso_fortran_env, only: output_unit
  use kinds, only: dp, pi
  use params, only: quiet
  use state, only: npart, nleft, t, x, y, z, am
  use parallel, only: is_root
  use history_row, only: write_row
  implicit none
  private
  public :: biout, biout_values

contains

  !> The seven values of one biout.sph line (t first) for the current state.
  subroutine biout_values(vals)
    real(dp), intent(out) :: vals(7)
    real(dp) :: c1(3), c2(3), rmax1, rmax2, bu1, bu2, r12, alpha, d(3)
    vals = 0
    if (npart < 1) return
    call star_shape(1, max(1, min(nleft, npart)), c1, rmax1, bu1)
    c2 = 0; rmax2 = 0; bu2 = 0; r12 = 0; alpha = 0
    if (nleft < npart .and. nleft >= 1) then
      call star_shape(nleft + 1, npart, c2, rmax2, bu2)
      bu2 = -bu2
      d = c2 - c1
      r12 = norm2(d)
      alpha = 0
      if (abs(d(1)) + abs(d(2)) > 0) alpha = atan2(d(2), d(1))
    end if
    vals = [t, r12, alpha, rmax1, rmax2, bu1, bu2]
  end subroutine biout_values

  !> BIOUT (spec §10.3): one line on `unit` (rank 0; nothing when unit = -1) and stdout.
  subroutine biout(unit)
    integer, intent(in) :: unit
    real(dp) :: vals(7)
    call biout_values(vals)
    if (.not. is_root()) return
    if (.not. quiet) then
      write(output_unit, '(a,f8.5,a,f8.4,a,f8.4)') ' BIOUT: r=', vals(2), ' Rl=', vals(4), &
           ' Rr=', vals(5)
      flush(output_unit)
    end if
    call write_row(unit, vals, '(7e14.6)')
  end subroutine biout

  !> Centre of mass c of particles i1..i2, the largest distance rmax of one of them from c,
  !> and the bulge angle bu of that particle (x-y plane, modulo pi, in (-pi/2, pi/2]).
  subroutine star_shape(i1, i2, c, rmax, bu)
    integer,  intent(in)  :: i1, i2
    real(dp), intent(out) :: c(3), rmax, bu
    real(dp) :: mass, r2, r2max, dx, dy
    integer :: i, ibu
    mass = sum(am(i1:i2))
    c = 0
    if (mass > 0) c = [sum(am(i1:i2) * x(i1:i2)), sum(am(i1:i2) * y(i1:i2)), &
         sum(am(i1:i2) * z(i1:i2))] / mass
    r2max = -1
    ibu = i1
    do i = i1, i2
      r2 = (x(i) - c(1))**2 + (y(i) - c(2))**2 + (z(i) - c(3))**2
      if (r2 > r2max) then
        r2max = r2
        ibu = i
      end if
    end do
    rmax = sqrt(max(r2max, 0.0_dp))
    dx = x(ibu) - c(1)
    dy = y(ibu) - c(2)
    bu = 0
    if (abs(dx) + abs(dy) > 0) then
      bu = atan2(dy, dx)
      ! an axis, not a direction: fold into (-pi/2, pi/2] (= atan(dy/dx) where defined)
      if (bu > 0.5_dp * pi) bu = bu - pi
      if (bu <= -0.5_dp * pi) bu = bu + pi
    end if
  end subroutine star_shape

end module binary_output
