!> integrator: the leapfrog of StarCrash, TSTEP, ADVANCE and LFSTART (spec §8.1-8.3).
!>
!> Between iterations x = x^n and v = v^{n+1/2} (the velocity runs half a step
!> ahead). ADVANCE drifts x by two half steps, rebuilds lists and densities at
!> x^{n+1}, predicts v^{n+1} = v^{n+1/2} + dt/2 a^n for the velocity-dependent
!> forces, computes a^{n+1} (VDOTS) and kicks v to v^{n+3/2}.
!> With AV (NAV >= 1, NRELAX = 0) the entropy is advanced time-centred: A by dt/2
!> with the old dA/dt, ADOTS at the half-step positions x^{n+1/2} with v^{n+1/2},
!> then A^{n+1} = A^n + dt dA/dt^{n+1/2} (spec §8.2 steps 2 and 4).
!> TSTEP: dt = CN min_i min(dt_vel, sqrt(h_i/|a_i|)) (spec §8.1, with the sane
!> NAV wiring of §11 B5: NAV = 1 and 2 use UIJMAX, a speed for both (module forces),
!> NAV = 3 the compression rate h max(0, -div v)), clipped so that T + DT does not pass TF.
!> Timing (module timing): ADOTS is timed here as ph_hydro; NENE and RHOS (density%nene_rhos)
!> and VDOTS (module forces) time their parts themselves.
!> NGRADH = 1 (module gradh) runs advance_kdk instead: kick-drift-kick with one force pass per
!> step, the kick resynchronised by TSTEP where the step changes (resynchronise_kick).
!> Run-time parameters: TF, NAV, NRELAX, CN (the Courant factor, default 0.6 as in StarCrash),
!> NGRADH.
module integrator
  use kinds, only: dp
  use params, only: tf, nav, nrelax, cn, tiny, alpha, beta, quiet, gam, ngradh, nintvar, neos, &
       meanmu
  use state, only: npart, t, dt, initgr, x, y, z, vx, vy, vz, ux, uy, uz, hp, a, rho, nn, &
       vxdot, vydot, vzdot, adot, uijmax, divv, molweight, ensure_molweight, nptm, &
       ptm_x, ptm_y, ptm_z, ptm_vx, ptm_vy, ptm_vz, ptm_ax, ptm_ay, ptm_az, ptm_h
  use parallel, only: gravquant, is_root, abort_run
  use eos, only: csound, energy_from_entropic_a
  use density, only: nene_rhos, pressure_factors
  use forces, only: vdots, adots
  use relaxation, only: cmadj
  use radiation_reaction, only: u_from_v
  use viscosity, only: switch_start
  use timing, only: timer_push, timer_pop, ph_hydro
  implicit none
  private
  public :: tstep, advance, lfstart

  real(dp), allocatable :: vxo(:), vyo(:), vzo(:), ao(:)

contains

  !> TSTEP (spec §8.1). The per-particle limits are computed a block of `chunk` particles
  !> at a time in loops without a reduction or a call (the square roots and divisions
  !> vectorise), then their minimum is taken: a minimum is exact in any order, so dt has
  !> the same bits as with one scalar loop (0.6 ms less per iteration at 97.7k), and the
  !> blocks may go to threads.
  subroutine tstep()
    integer, parameter :: chunk = 512
    integer :: i, i0, k, nk
    real(dp) :: dtmin, amag, cs(chunk), dtv(chunk), lim(chunk), dt_last
    dt_last = dt
    dtmin = 1.5e6_dp
    ! threads share the blocks out (a minimum is exact in any order: the same bits)
    !$omp parallel do schedule(static) private(nk, cs, dtv, lim, k, i, amag) reduction(min:dtmin)
    do i0 = 1, npart, chunk
      nk = min(chunk, npart - i0 + 1)
      ! the sound speed of eos%entropic_sound_speed, inline (a call would keep the loop scalar)
      if (nintvar == 2) then
        cs(1:nk) = csound(i0:i0+nk-1)
      else if (gam == 2.0_dp) then
        cs(1:nk) = sqrt(gam * a(i0:i0+nk-1) * rho(i0:i0+nk-1))
      else
        cs(1:nk) = sqrt(gam * a(i0:i0+nk-1) * rho(i0:i0+nk-1)**(gam - 1.0_dp))
      end if
      select case (nav)
      case (0)
        dtv(1:nk) = hp(i0:i0+nk-1) / cs(1:nk)
      case (1, 2, 4)
        ! sane wiring (spec §11 B5): UIJMAX is a speed for both, the Monaghan max |mu_ij|
        ! and, for Balsara, max (c_i+c_j)/2 |mu_ij| (module forces). The Cullen-Dehnen switch
        ! (NAV = 4) takes the step of its maximum ALPHA, as Phantom's Courant step does not
        ! follow the switch either: alpha_i jumps to alpha_loc within one force evaluation
        ! when a shock arrives (module viscosity), so a step sized by the quiescent alpha_i
        ! (and a beta term scaled by it) carried the full viscosity too far: a head-on
        ! collision of two relaxed MESA Suns at CN = 0.6 lost 9.0e-3 of its energy, 7.5e-4
        ! with this (1.9 times the steps)
        dtv(1:nk) = hp(i0:i0+nk-1) / (cs(1:nk) * (1 + 1.2_dp * alpha) + &
             1.2_dp * beta * uijmax(i0:i0+nk-1))
      case (3)
        ! Hernquist-Katz: the compression rate h |div v| (B5)
        dtv(1:nk) = hp(i0:i0+nk-1) / (cs(1:nk) * (1 + 1.2_dp * alpha) + &
             1.2_dp * beta * hp(i0:i0+nk-1) * max(0.0_dp, -divv(i0:i0+nk-1)))
      case default
        dtv(1:nk) = 0   ! an illegal NAV (VDOTS stops the run on it)
      end select
      if (nintvar == 2) then
        ! the energy equation cools expanding gas explicitly: u must not fall by more than
        ! CN of itself in a step (u/|du/dt|, for du/dt < 0), or it could pass zero
        dtv(1:nk) = min(dtv(1:nk), a(i0:i0+nk-1) / max(abs(adot(i0:i0+nk-1)), &
             tiny * a(i0:i0+nk-1)))
      end if
      do k = 1, nk
        i = i0 + k - 1
        amag = sqrt(vxdot(i)**2 + vydot(i)**2 + vzdot(i)**2)
        ! particles without neighbours do not limit the step
        lim(k) = merge(min(dtv(k), sqrt(hp(i) / (amag + tiny))), dtmin, nn(i) /= 0)
      end do
      do k = 1, nk
        dtmin = min(dtmin, lim(k))
      end do
    end do
    !$omp end parallel do
    ! a point mass moves at most about its softening length's worth per sqrt(h/|a|)
    do k = 1, nptm
      amag = sqrt(ptm_ax(k)**2 + ptm_ay(k)**2 + ptm_az(k)**2)
      dtmin = min(dtmin, sqrt(ptm_h(k) / (amag + tiny)))
    end do
    dt = cn * dtmin
    if (t + dt > tf) dt = tf - t
    if (ngradh == 1) call resynchronise_kick(dt_last)
  end subroutine tstep

  !> NGRADH = 1: the leapfrog becomes kick-drift-kick with variable steps. StarCrash kicks
  !> v^{n+1/2} by the step just taken, dt_n, at the end of step n (ADVANCE), where KDK kicks
  !> by (dt_n + dt_{n+1})/2: the velocity between iterations is v^n + dt_n/2 a^n, and a step
  !> that differs from the last one leaves an O(dt_{n+1} - dt_n) error in the kinetic
  !> energy (first order in time where the steps change, as after a blast). Once TSTEP knows
  !> dt_{n+1}, v gets the missing (dt_{n+1} - dt_n)/2 a^n. dt_last = 0 (LFSTART, or a restart
  !> without the step in restart.aux) adds nothing. Time-reversible: Hairer, Lubich & Wanner
  !> (2003), Geometric Numerical Integration, sect. VIII.3 (Störmer-Verlet with step changes).
  subroutine resynchronise_kick(dt_last)
    real(dp), intent(in) :: dt_last
    real(dp) :: dkick
    if (dt_last <= 0) return
    dkick = 0.5_dp * (dt - dt_last)
    vx(1:npart) = vx(1:npart) + dkick * vxdot(1:npart)
    vy(1:npart) = vy(1:npart) + dkick * vydot(1:npart)
    vz(1:npart) = vz(1:npart) + dkick * vzdot(1:npart)
    call kick_point_masses(dkick)
    call u_from_v()
  end subroutine resynchronise_kick

  !> ADVANCE: one step of length DT (spec §8.2, with the u/v distinction of §7.4).
  subroutine advance()
    real(dp) :: dth
    logical :: entropy
    if (ngradh == 1) then
      call advance_kdk()
      return
    end if
    call ensure_scratch()
    dth = 0.5_dp * dt
    entropy = (nav >= 1 .and. nrelax == 0)
    if (entropy) then
      ao(1:npart) = a(1:npart)
      a(1:npart) = a(1:npart) + dth * adot(1:npart)
    end if
    call drift(dth)
    if (entropy) then
      ! dA/dt at the half step, with v^{n+1/2}: a time-centred entropy update
      call nene_rhos(.not. quiet)
      call timer_push(ph_hydro)
      call adots()
      call timer_pop()
      a(1:npart) = ao(1:npart) + dt * adot(1:npart)
    end if
    call drift(dth)
    if (nrelax >= 1) call cmadj()
    call nene_rhos(.not. quiet)
    call forces_and_kick()
    t = t + dt
  end subroutine advance

  !> VDOTS at the new positions, seen with the predicted v^{n+1} = v^{n+1/2} + dt/2 a^n (what
  !> the velocity-dependent forces, drag and AV, see), then the kick v^{n+1/2} + dt a^{n+1} and
  !> §7.4's u = v + (0.8/SOL^5) Q3 v once radiation reaction runs (INITGR = 3), else u = v.
  subroutine forces_and_kick()
    real(dp) :: dth
    dth = 0.5_dp * dt
    vxo(1:npart) = vx(1:npart); vyo(1:npart) = vy(1:npart); vzo(1:npart) = vz(1:npart)
    vx(1:npart) = vxo(1:npart) + dth * vxdot(1:npart)
    vy(1:npart) = vyo(1:npart) + dth * vydot(1:npart)
    vz(1:npart) = vzo(1:npart) + dth * vzdot(1:npart)
    call vdots()
    if (nintvar == 2) call correct_energy_rates(dth)
    call kick_point_masses(dt)
    vx(1:npart) = vxo(1:npart) + dt * vxdot(1:npart)
    vy(1:npart) = vyo(1:npart) + dt * vydot(1:npart)
    vz(1:npart) = vzo(1:npart) + dt * vzdot(1:npart)
    call u_from_v()
  end subroutine forces_and_kick

  !> NINTVAR = 2: the force pass saw the predicted v^{n+1} = v^{n+1/2} + dt/2 a^n and
  !> u^{n+1} = u^n + dt du/dt^n. u is not a function of the positions as A is, so these
  !> first-order predictions leave an energy error that accumulates: 7e-3 over t = 10..15 in
  !> the relaxed dyn1es star at CN = 0.6 (the entropy form: 6e-6). The hydrodynamic sums are
  !> therefore evaluated once more at the same positions with v and u corrected by the new
  !> rates (a trapezoidal corrector, gravity kept): 4.9e-5 there. It costs one hydro pass, no
  !> density solve and no gravity.
  subroutine correct_energy_rates(dth)
    real(dp), intent(in) :: dth
    vx(1:npart) = vxo(1:npart) + dth * vxdot(1:npart)
    vy(1:npart) = vyo(1:npart) + dth * vydot(1:npart)
    vz(1:npart) = vzo(1:npart) + dth * vzdot(1:npart)
    a(1:npart) = ao(1:npart) + dth * adot(1:npart)
    call pressure_factors()
    call vdots(again=.true.)
  end subroutine correct_energy_rates

  !> ADVANCE for NGRADH = 1: kick-drift-kick with one force evaluation per step (the
  !> velocity between iterations is v^n + dt_n/2 a^n, resynchronised by TSTEP). The entropy is
  !> a KDK variable too: with AV, A^{n+1/2} = A^n + dt/2 dA/dt^n, the forces and dA/dt^{n+1}
  !> are evaluated at x^{n+1} with the predicted v^{n+1} and A^{n+1} = A^n + dt dA/dt^n, in
  !> one pass (module forces), and A^{n+1} = A^{n+1/2} + dt/2 dA/dt^{n+1}. The AV work and
  !> its heating then come from the same Pi_ij at the same time level. One density solve per
  !> step instead of StarCrash's two (its half-step RHOS for ADOTS).
  !> NINTVAR = 2: u is advanced the same way at every step (its du/dt has the P dV work,
  !> also while relaxing and without AV, where it keeps each particle on its adiabat).
  subroutine advance_kdk()
    real(dp) :: dth
    logical :: entropy
    call ensure_scratch()
    dth = 0.5_dp * dt
    entropy = (nintvar == 2 .or. (nav >= 1 .and. nrelax == 0))
    if (entropy) then
      ao(1:npart) = a(1:npart) + dth * adot(1:npart)
      a(1:npart) = a(1:npart) + dt * adot(1:npart)
    end if
    call drift(dt)
    if (nrelax >= 1) call cmadj()
    call nene_rhos(.not. quiet)
    call forces_and_kick()
    if (entropy) then
      a(1:npart) = ao(1:npart) + dth * adot(1:npart)
      call pressure_factors()
    end if
    t = t + dt
  end subroutine advance_kdk

  !> The kick of the point masses (module point_masses; at rest while relaxing).
  subroutine kick_point_masses(dkick)
    real(dp), intent(in) :: dkick
    if (nptm == 0 .or. nrelax /= 0) return
    ptm_vx = ptm_vx + dkick * ptm_ax
    ptm_vy = ptm_vy + dkick * ptm_ay
    ptm_vz = ptm_vz + dkick * ptm_az
  end subroutine kick_point_masses

  !> Drift x by dth with the coordinate velocity: u when INITGR = 3 (radiation reaction,
  !> spec §7.4, §8.2 steps 3 and 5), else the leapfrog v. The point masses drift with theirs.
  subroutine drift(dth)
    real(dp), intent(in) :: dth
    if (nptm > 0 .and. nrelax == 0) then
      ptm_x = ptm_x + dth * ptm_vx
      ptm_y = ptm_y + dth * ptm_vy
      ptm_z = ptm_z + dth * ptm_vz
    end if
    if (initgr == 3) then
      x(1:npart) = x(1:npart) + dth * ux(1:npart)
      y(1:npart) = y(1:npart) + dth * uy(1:npart)
      z(1:npart) = z(1:npart) + dth * uz(1:npart)
    else
      x(1:npart) = x(1:npart) + dth * vx(1:npart)
      y(1:npart) = y(1:npart) + dth * vy(1:npart)
      z(1:npart) = z(1:npart) + dth * vz(1:npart)
    end if
  end subroutine drift

  subroutine ensure_scratch()
    if (allocated(vxo)) then
      if (size(vxo) == npart) return
      deallocate(vxo, vyo, vzo, ao)
    end if
    allocate(vxo(npart), vyo(npart), vzo(npart), ao(npart))
  end subroutine ensure_scratch

  !> LFSTART (spec §8.3): forces at t = 0 and the first half kick.
  !> T is set to 0 first: every setup starts at T = 0, and in a process that ran the core
  !> before (Python) the T of that run would otherwise clip this first step at TF.
  !> NINTVAR = 2: the polytropic setups give the entropic variable A; `a_is_entropic` (the
  !> default) turns it into u at the SPH density of the start (module eos,
  !> energy_from_entropic_a: the same pressure). Setups that give u pass .false.
  subroutine lfstart(a_is_entropic)
    logical, intent(in), optional :: a_is_entropic
    integer :: ibad
    logical :: convert
    if (is_root() .and. .not. quiet) write(*, '(a)') ' LFSTART: starting'
    t = 0
    dt = 0   ! no step before this one (the KDK resynchronisation of NGRADH = 1 adds nothing)
    adot(1:npart) = 0
    if (nav == 4) call switch_start()
    call gravquant(npart)
    if (neos == 1) call ensure_molweight(meanmu)   ! the setups without a composition
    convert = (nintvar == 2)
    if (present(a_is_entropic)) convert = convert .and. a_is_entropic
    call nene_rhos(.not. quiet)
    if (convert) then
      ! the POR2 of that density read A as u (A > 0 is a valid u): recomputed from the new u
      call energy_from_entropic_a(npart, rho, a, ibad, molweight)
      if (ibad /= 0) call abort_run('LFSTART: no gas + radiation state of the pressure A '// &
           'rho^GAM of the setup for a particle (NEOS=1)', 3)
      call pressure_factors()
    end if
    call vdots()
    call tstep()
    vx(1:npart) = vx(1:npart) + 0.5_dp * dt * vxdot(1:npart)
    vy(1:npart) = vy(1:npart) + 0.5_dp * dt * vydot(1:npart)
    vz(1:npart) = vz(1:npart) + 0.5_dp * dt * vzdot(1:npart)
    call kick_point_masses(0.5_dp * dt)
    ux(1:npart) = vx(1:npart); uy(1:npart) = vy(1:npart); uz(1:npart) = vz(1:npart)
    if (is_root() .and. .not. quiet) then
      write(*, '(a,es16.8)') ' Initial dth=', 0.5_dp * dt
      write(*, '(a)') ' LFSTART: closing'
    end if
  end subroutine lfstart

end module integrator
