!> radiation_reaction: DOQGRAV, the Blanchet-Damour-Schaefer (BDS) radiation reaction
!> of spec §7.2 and the u/v relation of §7.4 (Faber & Rasio 2000).
!>
!> Each call (once per VDOTS while NGRAVRAD = 1 and NRELAX = 0):
!>   1. QGRAV2: g, Phi and the tidal tensor g_ab = -d2 Phi/dx_a dx_b (gravity_fft);
!>   2. Q2 = STF of p_ab = 2 sum_i m_i (v_a v_b + x_a g_b): the second time derivative of the
!>      traceless mass quadrupole (virial form; pressure is isotropic and drops out of the STF);
!>   3. Q3 = (Q2 - Q2_old)/DT, the backward difference between consecutive calls
!>      (sane B13: Q3 = 0 when DT = 0, as in the call inside LFSTART);
!>   4. QGRAVRAD: -grad R with lap R = 4 pi (Q3_ab x_b) d_a rho;
!>   5. du5_a = Q3_ab g_b + g_ab (Q3 x)_b = -d_a(x Q3 grad Phi), and from the third call on
!>      (INITGR >= 3) FREAC = 0.4 (-grad R - du5)/SOL^5, else FREAC = 0.
!> Start-up counter INITGR: 0 -> 1 (Q2 = 0) -> 2 after the first call, 3 after the second;
!> the force acts from the third call on (the first two Q3 are not valid yet).
!> u_from_v (§7.4): u = v + (0.8/SOL^5) Q3 v when INITGR = 3, else u = v.
!> Every sum runs over all particles on every rank in the same order (replicated data; the
!> QGRAV2/QGRAVRAD outputs are identical on all ranks), so the result does not depend on
!> the number of ranks.
!> Run-time parameters: SOL (speed of light, code units), NGR and the gravity box, GRAVSELF.
module radiation_reaction
  use, intrinsic :: iso_fortran_env, only: output_unit
  use kinds, only: dp
  use params, only: ngr, ngradh, sol, quiet, gravself, &
       xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim
  use state, only: npart, nleft, t, dt, initgr, q2, q3, x, y, z, vx, vy, vz, ux, uy, uz, &
       am, gx, gy, gz, grpot, freacx, freacy, freacz, ensure_freac
  use parallel, only: is_root
  use gravity_fft, only: qgrav2, qgravrad
  use gravity_short, only: kernel_softened_gravity
  implicit none
  private

  integer, public :: npout_rr = 0    !< particles off the gravity grid at the last QGRAV2
  real(dp), allocatable :: tid(:, :), dpx(:), dpy(:), dpz(:)

  public :: doqgrav, u_from_v, stf_second_derivative

contains

  !> STF part of p_ab = 2 sum m (v_a v_b + x_a g_b) (spec §7.2 step 4), as
  !> (xx, xy, xz, yy, yz, zz). Pure: the sums run over i = 1..n in order.
  pure function stf_second_derivative(n, m, xp, yp, zp, vxp, vyp, vzp, gxp, gyp, gzp) &
       result(q)
    integer,  intent(in) :: n
    real(dp), intent(in) :: m(n), xp(n), yp(n), zp(n), vxp(n), vyp(n), vzp(n), &
         gxp(n), gyp(n), gzp(n)
    real(dp) :: q(6)
    real(dp) :: p(3, 3), r(3), v(3), g(3)
    integer :: i, k, l
    p = 0.0_dp
    do i = 1, n
      r = [xp(i), yp(i), zp(i)]
      v = [vxp(i), vyp(i), vzp(i)]
      g = [gxp(i), gyp(i), gzp(i)]
      do l = 1, 3
        do k = 1, 3
          p(k, l) = p(k, l) + m(i) * (v(k) * v(l) + r(k) * g(l))
        end do
      end do
    end do
    p = 2.0_dp * p
    q(1) = (2 * p(1, 1) - p(2, 2) - p(3, 3)) / 3
    q(4) = (2 * p(2, 2) - p(1, 1) - p(3, 3)) / 3
    q(6) = (2 * p(3, 3) - p(1, 1) - p(2, 2)) / 3
    q(2) = 0.5_dp * (p(1, 2) + p(2, 1))
    q(3) = 0.5_dp * (p(1, 3) + p(3, 1))
    q(5) = 0.5_dp * (p(2, 3) + p(3, 2))
  end function stf_second_derivative

  !> DOQGRAV (spec §7.2): gravity (GX..GRPOT), Q2, Q3 and the reaction force FREAC.
  !> Collective (calls QGRAV2 and QGRAVRAD).
  subroutine doqgrav()
    real(dp) :: box(9), q2old(6), du5(3), s(3), g(3), c5, f1(3), f2(3), djz, m1, m2
    integer :: i, n

    n = npart
    call ensure_work(n)
    call ensure_freac()
    if (initgr == 0) then
      initgr = 1
      q2 = 0.0_dp
    end if
    q2old = q2

    box = [xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim]
    call qgrav2(n, x(1:n), y(1:n), z(1:n), am(1:n), ngr, box, t, gx(1:n), gy(1:n), gz(1:n), &
         grpot(1:n), tid, npout_rr, gravself /= 0, .not. quiet)
    ! NGRADH = 1: the forces of the kernel-softened gravity (module gravity_short); the tidal
    ! tensor and the radiation-reaction potential stay those of the CIC mesh
    if (ngradh == 1) call kernel_softened_gravity(box, npout_rr)
    xgrmin = box(1); xgrmax = box(2); ygrmin = box(3); ygrmax = box(4)
    zgrmin = box(5); zgrmax = box(6)

    q2 = stf_second_derivative(n, am(1:n), x(1:n), y(1:n), z(1:n), vx(1:n), vy(1:n), &
         vz(1:n), gx(1:n), gy(1:n), gz(1:n))
    ! B13 (sane): the first call, inside LFSTART, comes before TSTEP has set DT.
    if (dt > 0.0_dp) then
      q3 = (q2 - q2old) / dt
    else
      q3 = 0.0_dp
    end if
    if (is_root() .and. .not. quiet) then
      write(output_unit, '(a,6es14.6)') ' Q2:', q2
      write(output_unit, '(a,6es14.6)') ' Q3:', q3
    end if

    call qgravrad(n, x(1:n), y(1:n), z(1:n), am(1:n), box, q3, dpx, dpy, dpz)

    if (initgr >= 3) then
      c5 = 0.4_dp / sol**5
      do i = 1, n
        g = [gx(i), gy(i), gz(i)]
        s = sym_times(q3, [x(i), y(i), z(i)])
        du5 = sym_times(q3, g) + sym_times(tid(:, i), s)
        freacx(i) = c5 * (dpx(i) - du5(1))
        freacy(i) = c5 * (dpy(i) - du5(2))
        freacz(i) = c5 * (dpz(i) - du5(3))
      end do
    else
      freacx(1:n) = 0.0_dp
      freacy(1:n) = 0.0_dp
      freacz(1:n) = 0.0_dp
    end if

    if (is_root() .and. .not. quiet) then
      ! §7.2 step 8: mass-weighted reaction per star and dJz/dt.
      m1 = max(sum(am(1:nleft)), tiny(1.0_dp))
      m2 = max(sum(am(nleft + 1:n)), tiny(1.0_dp))
      f1 = [sum(am(1:nleft) * freacx(1:nleft)), sum(am(1:nleft) * freacy(1:nleft)), &
           sum(am(1:nleft) * freacz(1:nleft))] / m1
      f2 = [sum(am(nleft + 1:n) * freacx(nleft + 1:n)), sum(am(nleft + 1:n) * freacy(nleft + 1:n)), &
           sum(am(nleft + 1:n) * freacz(nleft + 1:n))] / m2
      djz = sum(am(1:n) * (x(1:n) * freacy(1:n) - y(1:n) * freacx(1:n)))
      write(output_unit, '(a,3es14.6)') ' DOQGRAV: FREAC star 1:', f1
      write(output_unit, '(a,3es14.6)') ' DOQGRAV: FREAC star 2:', f2
      write(output_unit, '(a,es14.6,a,i0)') ' DOQGRAV: dJz/dt=', djz, ' INITGR=', initgr
      flush(output_unit)
    end if

    if (initgr < 3) initgr = initgr + 1
  end subroutine doqgrav

  !> §7.4, after every ADVANCE: u = v + (0.8/SOL^5) Q3 v when INITGR = 3, else u = v.
  subroutine u_from_v()
    integer :: i
    real(dp) :: c5, du(3)
    if (initgr == 3) then
      c5 = 0.8_dp / sol**5
      do i = 1, npart
        du = c5 * sym_times(q3, [vx(i), vy(i), vz(i)])
        ux(i) = vx(i) + du(1)
        uy(i) = vy(i) + du(2)
        uz(i) = vz(i) + du(3)
      end do
    else
      ux(1:npart) = vx(1:npart)
      uy(1:npart) = vy(1:npart)
      uz(1:npart) = vz(1:npart)
    end if
  end subroutine u_from_v

  !> Symmetric tensor s = (xx, xy, xz, yy, yz, zz) times the vector v.
  pure function sym_times(s, v) result(w)
    real(dp), intent(in) :: s(6), v(3)
    real(dp) :: w(3)
    w(1) = s(1) * v(1) + s(2) * v(2) + s(3) * v(3)
    w(2) = s(2) * v(1) + s(4) * v(2) + s(5) * v(3)
    w(3) = s(3) * v(1) + s(5) * v(2) + s(6) * v(3)
  end function sym_times

  subroutine ensure_work(n)
    integer, intent(in) :: n
    if (allocated(dpx)) then
      if (size(dpx) == n) return
      deallocate(tid, dpx, dpy, dpz)
    end if
    allocate(tid(6, n), dpx(n), dpy(n), dpz(n))
  end subroutine ensure_work

end module radiation_reaction
