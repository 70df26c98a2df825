!> forces: VDOTS and ADOTS, the accelerations dv/dt and the entropy rates dA/dt
!> (spec §5.0, §5.3-5.5, and "After the hydro sums").
!>
!> One gather-scatter pair loop serves every scheme. For an owner i and j in L(i),
!> with D_ij = DW(u_i)/h_i^5 and w_ij = r_ij . v_ij:
!>   a_i  -= m_j/2 (POR2_i + POR2_j + Pi_ij) D_ij r_ij,  a_j += m_i/2 (...) D_ij r_ij
!>   dA_i += m_j/2 S_ij / rho_i^(G-1),  dA_j += m_i/2 S_ij / rho_j^(G-1),
!>   S_ij = (G-1)/2 Pi_ij D_ij w_ij,
!> so momentum and angular momentum are conserved to round-off (Pi_ij is symmetric).
!> Every scheme reads the owner's list through the rank-local slot ii = i - n_lower + 1
!> (spec §11 B4: NEWVDOTS used the global index), so results do not depend on the ranks.
!> Pi_ij = 0 for receding pairs (w_ij >= 0), otherwise
!>   NAV=1 Balsara (1995):   mu = h_ij w (f_i+f_j) / ((c_i+c_j)(r^2 + eta2 h_ij^2)),
!>                           Pi = (G/2)(POR2_i+POR2_j)(-alpha mu + beta mu^2)
!>   NAV=2 Monaghan (1989):  mu = w / (h_ij (r^2/h_ij^2 + eta2)), c_ij = sqrt((c_i^2+c_j^2)/2),
!>                           Pi = (-alpha mu c_ij + beta mu^2) / ((rho_i+rho_j)/2)
!>   NAV=3 Hernquist & Katz (1989): Pi = q_i/rho_i^2 + q_j/rho_j^2
!>   NAV=4 Cullen & Dehnen (2010): NAV = 2's Pi with alpha_ij = (alpha_i + alpha_j)/2 and
!>                           beta alpha_ij/ALPHA, alpha_i from module viscosity's switch
!> (the lines of Pi_ij are av_pair.inc, INCLUDEd into both pair loops).
!> NGRADH = 1 (module gradh) replaces the pressure part by the variational grad-h force
!> (owner_gradh_pairs, owner_gradh_pressure_pairs: momenta summed, then divided by m) and sums
!> dA/dt in the same pass as the accelerations (ADOTS adds nothing then).
!> AV acts only in dynamical runs (NRELAX = 0), as in the original. After the
!> hydrodynamic sums VDOTS adds self-gravity (QGRAV, NGR > 0) and, while relaxing,
!> the drag of RELAX. UIJMAX_i feeds the beta term of TSTEP as a speed (spec §11 B5):
!> max_j |mu_ij| for NAV = 2 (Monaghan's mu is a speed), max_j (c_i+c_j)/2 |mu_ij| for
!> NAV = 1 (Balsara's mu is dimensionless; Pi_ij ~ (c^2/rho)(-alpha mu + beta mu^2), so
!> c mu is its signal speed). Only the pairs with w_ij < 0 of the VDOTS call count.
!> DIVV and CURLV (CALCDIVV) are computed where a scheme needs them: NAV = 1 (Balsara
!> switch) and NAV = 3 (q_i, and the TSTEP term, also while relaxing as NEWVDOTS does).
!> Pairs of two particles without pressure (A = 0, c = 0) get no Balsara viscosity (the
!> original's mu would be 0/0 there).
!> Run-time parameters: NAV, ALPHA, BETA, ETA2, GAM, NGR, NRELAX, GRAVSELF, NKERNEL (the kernel
!> of the pair loops, kernel_blocks.inc), NGRADH.
module forces
  use kinds, only: dp, pi
  use params, only: nav, nkernel, ngradh, nintvar, ngr, nrelax, ngravrad, gravself, quiet, gam, alpha, &
       beta, eta2, xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim
  use state, only: npart, t, dt, alphaav, x, y, z, vx, vy, vz, am, hp, a, rho, por2, vxdot, &
       vydot, vzdot, adot, gx, gy, gz, grpot, divv, curlv, uijmax, freacx, freacy, freacz, ensure_freac, &
       nptm
  use parallel, only: n_lower, n_upper, sum_reduce, max_reduce, abort_run
  use neighbours, only: nbr_start, nbr_end, nbr_list, longest_list, list_scatter_windows, &
       reserve_records, reserve_owner_records
  use viscosity, only: calcdivv, balsara_factor, hk_pressure, switch_update, switch_gradients
  use eos, only: sound_speeds
  use gradh, only: psi
  use gravity_fft, only: qgrav
  use gravity_short, only: kernel_softened_gravity
  use radiation_reaction, only: doqgrav
  use relaxation, only: relax
  use point_masses, only: point_mass_gravity
  use timing, only: timer_push, timer_pop, ph_hydro, ph_grav
  use threads, only: nthreads, tlo, thi, wlo, whi, records, scatter_buffer, replay_records, &
       first_in_window, contested, adds_directly
  implicit none
  private

  integer, public :: npout_grav = 0   !< particles off the gravity grid at the last QGRAV
  real(dp) :: beta_per_alpha = 0      !< BETA/ALPHA of the Cullen-Dehnen switch (NAV = 4)
  !> the factor of the AV heating S_ij: GAM - 1 for dA/dt (NINTVAR = 1), 1 for du/dt (NINTVAR = 2)
  real(dp) :: heat_factor = 0
  real(dp), allocatable :: acc(:), cs(:), fac(:), rgm1(:), heat(:)

  public :: vdots, adots, hydro_accelerations, gravity

contains

  !> VDOTS: total acceleration into VXDOT, VYDOT, VZDOT. Timed (module timing): the
  !> hydro sums as ph_hydro, QGRAV/DOQGRAV as ph_grav; the rest counts to the caller's phase.
  !> again = .true.: the corrector pass of NINTVAR = 2 (module integrator) at the same positions:
  !> the hydrodynamic sums with the corrected v and u, the gravity of the last call (it does not
  !> depend on them) and no second update of the Cullen-Dehnen switch.
  subroutine vdots(again)
    logical, intent(in), optional :: again
    logical :: repeat
    repeat = present_true(again)
    call timer_push(ph_hydro)
    call hydro_accelerations(repeat)
    call timer_pop()
    if (ngr > 0) then
      call timer_push(ph_grav)
      ! spec §5 "After the hydro sums": BDS radiation reaction in dynamical runs (§7.2)
      if (repeat) then
        continue
      else if (ngravrad == 1 .and. nrelax == 0) then
        call doqgrav()
      else
        call gravity()
      end if
      ! softened point masses (MCO): their gravity on the gas and the gas's on them
      if (nptm > 0 .and. .not. repeat) call point_mass_gravity()
      call timer_pop()
      vxdot(1:npart) = vxdot(1:npart) + gx(1:npart)
      vydot(1:npart) = vydot(1:npart) + gy(1:npart)
      vzdot(1:npart) = vzdot(1:npart) + gz(1:npart)
      if (ngravrad == 1) then
        ! also while relaxing, as the original: FREAC is zero until DOQGRAV sets it
        call ensure_freac()
        vxdot(1:npart) = vxdot(1:npart) + freacx(1:npart)
        vydot(1:npart) = vydot(1:npart) + freacy(1:npart)
        vzdot(1:npart) = vzdot(1:npart) + freacz(1:npart)
      end if
    end if
    if (nrelax /= 0) call relax()
  end subroutine vdots

  !> Hydrodynamic (pressure + AV) accelerations, the BALVDOTS/CLAVDOTS/NEWVDOTS dispatch.
  !> again: the switch of NAV = 4 is not advanced (vdots).
  subroutine hydro_accelerations(again)
    logical, intent(in), optional :: again
    logical :: with_av
    if (nav < 0 .or. nav > 4) call abort_run('VDOTS: ILLEGAL VALUE OF NAV', 2)
    with_av = (nav /= 0 .and. nrelax == 0)
    ! Balsara needs div v and curl v; NEWVDOTS computes div v even while relaxing (TSTEP
    ! uses it for NAV = 3); Monaghan needs neither
    if ((with_av .and. nav == 1) .or. nav == 3) call calcdivv()
    if (with_av .and. nav == 4 .and. .not. present_true(again)) then
      ! the Cullen-Dehnen switch at the new positions (module viscosity)
      call switch_gradients()
      call switch_update(dt)
    end if
    call pair_sums(with_av, .true., .false.)
  end subroutine hydro_accelerations

  !> ADOTS: dA/dt from the AV (only while NRELAX = 0; dA/dt = 0 for GAM = 1, fixing B28).
  subroutine adots()
    if (nrelax /= 0) return
    if (ngradh == 1) return   ! dA/dt came with the accelerations (owner_gradh_pairs)
    if (nav < 1 .or. nav > 4) call abort_run('ADOTS: ILLEGAL VALUE OF NAV', 2)
    if (gam == 1.0_dp) then
      adot(1:npart) = 0
      return
    end if
    ! Monaghan and the Cullen-Dehnen switch (whose alpha_i VDOTS keeps) need no div v here
    if (nav == 1 .or. nav == 3) call calcdivv()
    call pair_sums(.true., .false., .true.)
  end subroutine adots

  !> The pair loop. want_acc: VXDOT..; want_adot: ADOT.
  subroutine pair_sums(with_av, want_acc, want_adot)
    logical, intent(in) :: with_av, want_acc, want_adot
    integer :: n, it

    n = npart
    call ensure_work(n)
    acc = 0
    if (nintvar == 2) then
      ! du/dt = rho^(GAM-1)/(GAM-1) dA/dt: the heating of the same Pi_ij without the conversion
      heat_factor = 1
      rgm1(1:n) = 1
    else
      heat_factor = gam - 1.0_dp
    end if
    if (with_av) then
      call sound_speeds(n, a, rho, cs)
      if (nintvar /= 2) rgm1(1:n) = rho(1:n)**(gam - 1.0_dp)
      select case (nav)
      case (1)
        fac(1:n) = balsara_factor(divv(1:n), curlv(1:n), cs(1:n), hp(1:n))
      case (3)
        fac(1:n) = hk_pressure(divv(1:n), cs(1:n), hp(1:n), rho(1:n)) / rho(1:n)**2
      case (4)
        fac(1:n) = alphaav(1:n)
        beta_per_alpha = 0
        if (alpha > 0) beta_per_alpha = beta / alpha
      end select
    end if
    if (want_acc .and. (nav == 1 .or. nav == 2 .or. nav == 4)) uijmax(1:n) = 0

    if (want_acc .and. ngradh == 1) then
      ! the variational equations (module gradh): momenta m a summed, then divided by m; with
      ! AV the entropy rates of the same Pi_ij in the same pass (the KDK of module integrator)
      heat = 0
      call list_scatter_windows()
      !$omp parallel do schedule(static, 1)
      do it = 0, nthreads - 1
        call chunk_gradh_pairs(it, with_av, n)
      end do
      !$omp end parallel do
      if (with_av .or. nintvar == 2) then
        call replay_records(acc, n, heat)
        call sum_reduce(heat)
        adot(1:n) = heat(1:n)
      else
        call replay_records(acc, n)
      end if
    else
      ! StarCrash's pair loops, the owners in the chunks of module threads (each thread adds
      ! inside its window; the rest is replayed in order: the same bits with any thread count)
      call list_scatter_windows()
      !$omp parallel do schedule(static, 1)
      do it = 0, nthreads - 1
        call chunk_pairs(it, with_av, want_acc, want_adot, n)
      end do
      !$omp end parallel do
      call replay_records(acc, n)
    end if

    if (want_acc) then
      call sum_reduce(acc)
      if (ngradh == 1) then
        acc(1:n) = acc(1:n) / am(1:n)
        acc(n+1:2*n) = acc(n+1:2*n) / am(1:n)
        acc(2*n+1:3*n) = acc(2*n+1:3*n) / am(1:n)
      end if
      vxdot(1:n) = acc(1:n)
      vydot(1:n) = acc(n+1:2*n)
      vzdot(1:n) = acc(2*n+1:3*n)
      if (with_av .and. (nav == 1 .or. nav == 2 .or. nav == 4)) call max_reduce(uijmax(1:n))
    else if (want_adot) then
      call sum_reduce(acc(1:n))
      adot(1:n) = acc(1:n)
    end if
  end subroutine pair_sums

  !> The pair sums of NGRADH = 1 (owner_gradh_pairs, owner_gradh_pressure_pairs) of chunk t's
  !> owners into acc (and heat), as chunk_pairs.
  subroutine chunk_gradh_pairs(t, with_av, n)
    integer, intent(in) :: t, n
    logical, intent(in) :: with_av
    real(dp), allocatable :: bx(:), by(:), bz(:), bw(:)
    integer :: i, ii, nv, need
    real(dp) :: umax
    logical :: with_heat
    need = longest_list()
    allocate(bx(need), by(need), bz(need), bw(need))
    with_heat = with_av .or. nintvar == 2
    nv = merge(4, 3, with_heat)
    records(t)%nrec = 0
    call reserve_records(t, nv, tlo(t) - n_lower + 1, thi(t) - n_lower + 1, nbr_list)
    do i = tlo(t), thi(t)
      ii = i - n_lower + 1
      call reserve_owner_records(t, ii)
      if (with_heat) then
        call owner_gradh_pairs(i, nbr_start(ii), nbr_end(ii), nbr_list, n, with_av, &
             nintvar == 2, x, y, z, vx, vy, vz, am, hp, por2, rho, cs, fac, rgm1, psi, bx, &
             by, bz, bw, acc, heat, umax, wlo(t), whi(t), records(t))
        if (with_av .and. (nav == 1 .or. nav == 2 .or. nav == 4)) uijmax(i) = umax
      else
        call owner_gradh_pressure_pairs(i, nbr_start(ii), nbr_end(ii), nbr_list, n, x, y, z, &
             am, hp, por2, psi, bx, by, bz, bw, acc, wlo(t), whi(t), records(t))
      end if
    end do
  end subroutine chunk_gradh_pairs

  !> The pair sums of the owners of chunk t (module threads) into acc, with buffers of its own:
  !> pressure only (relaxation, NAV = 0; the pair factors vectorise with the kernel), or with
  !> AV (want_acc: accelerations and UIJMAX; want_adot: dA/dt).
  subroutine chunk_pairs(t, with_av, want_acc, want_adot, n)
    integer, intent(in) :: t, n
    logical, intent(in) :: with_av, want_acc, want_adot
    real(dp), allocatable :: bx(:), by(:), bz(:), bw(:), bh(:)
    integer :: i, ii, nv, need
    real(dp) :: umax
    need = longest_list()
    allocate(bx(need), by(need), bz(need), bw(need), bh(need))
    nv = merge(3, 1, want_acc)
    records(t)%nrec = 0
    call reserve_records(t, nv, tlo(t) - n_lower + 1, thi(t) - n_lower + 1, nbr_list)
    do i = tlo(t), thi(t)
      ii = i - n_lower + 1
      call reserve_owner_records(t, ii)
      if (want_acc .and. .not. (with_av .or. want_adot)) then
        call owner_pressure_pairs(i, nbr_start(ii), nbr_end(ii), nbr_list, n, x, y, z, am, &
             hp, por2, bx, by, bz, bw, bh, acc, wlo(t), whi(t), records(t))
      else
        call owner_pairs(i, nbr_start(ii), nbr_end(ii), nbr_list, n, with_av, want_acc, &
             want_adot, x, y, z, vx, vy, vz, am, hp, por2, rho, cs, fac, rgm1, bx, by, bz, &
             bw, acc, umax, wlo(t), whi(t), records(t))
        if (want_acc .and. with_av .and. (nav == 1 .or. nav == 2 .or. nav == 4)) uijmax(i) = umax
      end if
    end do
  end subroutine chunk_pairs

  !> The pairs of owner i (entries k1..k2 of list) into acc: the accelerations at
  !> acc(j), acc(n+j), acc(2n+j) (want_acc) or dA/dt at acc(j) (want_adot); umax =
  !> max_j |mu_ij| as a speed (NAV = 1, 2). Two passes: separations and kernel gradients
  !> first (no stores to shared arrays: the compiler vectorises it), then the sums. The
  !> arrays are dummy arguments so that the loops run in registers (module arrays are
  !> re-read through their descriptors after every store).
  subroutine owner_pairs(i, k1, k2, list, n, with_av, want_acc, want_adot, px, py, pz, &
       pvx, pvy, pvz, pm, ph, pp, prho, pcs, pfac, prgm1, bx, by, bz, bw, acc, umax, wl, wh, rec)
    integer, intent(in) :: i, k1, k2, list(*), n, wl, wh
    !> outside the window wl..wh a contribution is recorded, in order (module threads)
    type(scatter_buffer), intent(inout) :: rec
    logical, intent(in) :: with_av, want_acc, want_adot
    real(dp), intent(in) :: px(*), py(*), pz(*), pvx(*), pvy(*), pvz(*), pm(*), ph(*), pp(*), &
         prho(*), pcs(*), pfac(*), prgm1(*)
    real(dp), intent(inout) :: bx(*), by(*), bz(*), bw(*), acc(*)
    real(dp), intent(out) :: umax
    integer :: k, j, nlist
    real(dp) :: hi, dx, dy, dz, r2, dij, wij, hij, mu, pij, cij, sij, axi, ayi, azi, adi, &
         halfmi, halfmj, ci2, aij
    logical :: check, direct
    hi = ph(i)
    halfmi = 0.5_dp * pm(i)
    axi = 0; ayi = 0; azi = 0; adi = 0; umax = 0
    nlist = k2 - k1 + 1
    check = rec%check_contested
    call owner_separations(i, k1, nlist, list, px, py, pz, ph(i), bx, by, bz, bw)
    do k = 1, nlist
      j = list(k1 + k - 1)
      ! threads%adds_directly, written out: a call per pair would not be inlined across modules
      direct = (j >= wl .and. j <= wh)
      if (check .and. direct) direct = .not. contested(j)
      dx = bx(k); dy = by(k); dz = bz(k)
      r2 = dx*dx + dy*dy + dz*dz
      dij = bw(k)
      pij = 0
      if (with_av) then
        wij = dx*(pvx(i) - pvx(j)) + dy*(pvy(i) - pvy(j)) + dz*(pvz(i) - pvz(j))
        if (wij < 0) then
          include 'av_pair.inc'
          if (want_adot) then
            sij = 0.5_dp * heat_factor * pij * dij * wij
            halfmj = 0.5_dp * pm(j)
            adi = adi + halfmj * sij
            if (direct) then
              acc(j) = acc(j) + halfmi * sij / prgm1(j)
            else
              rec%nrec = rec%nrec + 1
              rec%rec_j(rec%nrec) = j
              rec%rec_v(1, rec%nrec) = halfmi * sij / prgm1(j)
            end if
          end if
        end if
      end if
      if (want_acc) then
        cij = (pp(i) + pp(j) + pij) * dij
        halfmj = 0.5_dp * pm(j)
        axi = axi - halfmj * cij * dx
        ayi = ayi - halfmj * cij * dy
        azi = azi - halfmj * cij * dz
        if (direct) then
          acc(j)       = acc(j)       + halfmi * cij * dx
          acc(n + j)   = acc(n + j)   + halfmi * cij * dy
          acc(2*n + j) = acc(2*n + j) + halfmi * cij * dz
        else
          rec%nrec = rec%nrec + 1
          rec%rec_j(rec%nrec) = j
          rec%rec_v(1, rec%nrec) = halfmi * cij * dx
          rec%rec_v(2, rec%nrec) = halfmi * cij * dy
          rec%rec_v(3, rec%nrec) = halfmi * cij * dz
        end if
      end if
    end do
    if (want_acc) call add_own(acc, n, i, axi, ayi, azi, wl, wh, rec)
    if (want_adot) then
      if (adds_directly(i, wl, wh, rec)) then
        acc(i) = acc(i) + adi / prgm1(i)
      else
        rec%nrec = rec%nrec + 1
        rec%rec_j(rec%nrec) = i
        rec%rec_v(1, rec%nrec) = adi / prgm1(i)
      end if
    end if
  end subroutine owner_pairs

  !> The owner's own sum (ax, ay, az) into acc(i), acc(n+i), acc(2n+i), or recorded when i is
  !> outside the window wl..wh (module threads).
  subroutine add_own(acc, n, i, ax, ay, az, wl, wh, rec)
    real(dp), intent(inout) :: acc(*)
    integer, intent(in) :: n, i, wl, wh
    real(dp), intent(in) :: ax, ay, az
    type(scatter_buffer), intent(inout) :: rec
    if (adds_directly(i, wl, wh, rec)) then
      acc(i) = acc(i) + ax
      acc(n + i) = acc(n + i) + ay
      acc(2*n + i) = acc(2*n + i) + az
    else
      rec%nrec = rec%nrec + 1
      rec%rec_j(rec%nrec) = i
      rec%rec_v(1, rec%nrec) = ax
      rec%rec_v(2, rec%nrec) = ay
      rec%rec_v(3, rec%nrec) = az
    end if
  end subroutine add_own

  !> The pairs of owner i for NGRADH = 1 (module gradh): the momenta m a into acc (acc(j),
  !> acc(n+j), acc(2n+j)). For j in L(i) (r_ij < 2 h_i), D_ij = D(r_ij, h_i):
  !>   m_i a_i -= F_ij r_ij,  m_j a_j += F_ij r_ij,
  !>   F_ij = m_i (m_j - psi_i) POR2_i D_ij + m_i m_j Pi_ij D_ij / 2,
  !> the first the term of h_i in the gradient of the Lagrangian (the term of h_j comes from
  !> owner j's list), the second the AV of StarCrash on the symmetrised kernel gradient (each
  !> owner's half, as in owner_pairs). heat gets dA/dt of the same Pi_ij and D_ij
  !> (the sums of ADOTS), so the AV work and heating cancel exactly at each evaluation.
  !> umax as in owner_pairs. with_av = .false.: no Pi_ij (relaxation, NAV = 0).
  !> energy (NINTVAR = 2): heat is du/dt and gets the work of the pressure term too,
  !>   du_i/dt = POR2_i sum_j (m_j - psi_i) D_ij w_ij  (+ the AV heating),
  !> i.e. m_i du_i/dt = sum_j F_ij w_ij of the pressure part of F_ij: the power -F_ij w_ij
  !> that the pair's forces do is returned to particle i exactly, so the total energy is
  !> conserved by the semi-discrete equations (this is P/rho^2 drho_i/dt of the same
  !> Lagrangian; Price 2012, J. Comput. Phys. 231, 759, sect. 3.3).
  subroutine owner_gradh_pairs(i, k1, k2, list, n, with_av, energy, px, py, pz, pvx, pvy, &
       pvz, pm, ph, pp, prho, pcs, pfac, prgm1, ppsi, bx, by, bz, bw, acc, heat, umax, wl, wh, rec)
    integer, intent(in) :: i, k1, k2, list(*), n, wl, wh
    !> below the window wl..wh a contribution is recorded (acc's three values, then heat's)
    type(scatter_buffer), intent(inout) :: rec
    logical, intent(in) :: with_av, energy
    real(dp), intent(in) :: px(*), py(*), pz(*), pvx(*), pvy(*), pvz(*), pm(*), ph(*), pp(*), &
         prho(*), pcs(*), pfac(*), prgm1(*), ppsi(*)
    real(dp), intent(inout) :: bx(*), by(*), bz(*), bw(*), acc(*), heat(*)
    real(dp), intent(out) :: umax
    integer :: k, j, nlist, kw
    real(dp) :: hi, dx, dy, dz, r2, wij, hij, mu, pij, ci2, fij, axi, ayi, azi, mi, mipi, psii, &
         sij, adi, aij, pdv, hj
    logical :: check, direct
    check = rec%check_contested
    hi = ph(i)
    mi = pm(i)
    mipi = mi * pp(i)
    psii = ppsi(i)
    axi = 0; ayi = 0; azi = 0; adi = 0; umax = 0; pdv = 0
    nlist = k2 - k1 + 1
    call owner_separations(i, k1, nlist, list, px, py, pz, ph(i), bx, by, bz, bw)
    ! the entries below the window come first (the list is sorted by index)
    kw = first_in_window(list(k1:k2), wl)
    do k = 1, nlist
      j = list(k1 + k - 1)
      ! threads%adds_directly, written out: a call per pair would not be inlined across modules
      direct = (k >= kw)
      if (check .and. direct) direct = .not. contested(j)
      dx = bx(k); dy = by(k); dz = bz(k)
      pij = 0
      hj = 0
      wij = dx*(pvx(i) - pvx(j)) + dy*(pvy(i) - pvy(j)) + dz*(pvz(i) - pvz(j))
      if (with_av .and. wij < 0) then
        r2 = dx*dx + dy*dy + dz*dz
        include 'av_pair.inc'
        ! dA/dt of ADOTS (owner_pairs): S_ij = (G-1)/2 Pi_ij D_ij w_ij, halves to i and j
        ! (du/dt for NINTVAR = 2: heat_factor 1, prgm1 1)
        sij = 0.5_dp * heat_factor * pij * bw(k) * wij
        adi = adi + 0.5_dp * pm(j) * sij
        hj = 0.5_dp * mi * sij / prgm1(j)
        if (direct) heat(j) = heat(j) + hj
      end if
      if (energy) pdv = pdv + (pm(j) - psii) * bw(k) * wij
      fij = (mipi * (pm(j) - psii) + 0.5_dp * mi * pm(j) * pij) * bw(k)
      axi = axi - fij * dx
      ayi = ayi - fij * dy
      azi = azi - fij * dz
      if (direct) then
        acc(j)       = acc(j)       + fij * dx
        acc(n + j)   = acc(n + j)   + fij * dy
        acc(2*n + j) = acc(2*n + j) + fij * dz
      else
        ! (a zero heat where the pair has none: heat is never -0, so adding it changes no bit)
        rec%nrec = rec%nrec + 1
        rec%rec_j(rec%nrec) = j
        rec%rec_v(1:4, rec%nrec) = [fij * dx, fij * dy, fij * dz, hj]
      end if
    end do
    ! heat(i) gets (heat(i) + adi) + POR2_i pdv with NINTVAR = 2: recorded as two records
    hj = adi
    if (.not. energy) hj = adi / prgm1(i)
    if (adds_directly(i, wl, wh, rec)) then
      acc(i) = acc(i) + axi
      acc(n + i) = acc(n + i) + ayi
      acc(2*n + i) = acc(2*n + i) + azi
      heat(i) = heat(i) + hj
      if (energy) heat(i) = heat(i) + pp(i) * pdv
    else
      rec%nrec = rec%nrec + 1
      rec%rec_j(rec%nrec) = i
      rec%rec_v(1:4, rec%nrec) = [axi, ayi, azi, hj]
      if (energy) then
        rec%nrec = rec%nrec + 1
        rec%rec_j(rec%nrec) = i
        rec%rec_v(1:4, rec%nrec) = [0.0_dp, 0.0_dp, 0.0_dp, pp(i) * pdv]
      end if
    end if
  end subroutine owner_gradh_pairs

  !> owner_gradh_pairs without AV (relaxation, NAV = 0): the pair factors F_ij = m_i (m_j -
  !> psi_i) POR2_i D_ij in the vectorised first pass, then the scatter, as owner_pressure_pairs.
  subroutine owner_gradh_pressure_pairs(i, k1, k2, list, n, px, py, pz, pm, ph, pp, ppsi, bx, &
       by, bz, bf, acc, wl, wh, rec)
    integer, intent(in) :: i, k1, k2, list(*), n, wl, wh
    type(scatter_buffer), intent(inout) :: rec
    real(dp), intent(in) :: px(*), py(*), pz(*), pm(*), ph(*), pp(*), ppsi(*)
    real(dp), intent(inout) :: bx(*), by(*), bz(*), bf(*), acc(*)
    integer :: k, j, nlist
    real(dp) :: mipi, psii
    mipi = pm(i) * pp(i)
    psii = ppsi(i)
    nlist = k2 - k1 + 1
    call owner_separations(i, k1, nlist, list, px, py, pz, ph(i), bx, by, bz, bf)
    do k = 1, nlist
      j = list(k1 + k - 1)
      bf(k) = mipi * (pm(j) - psii) * bf(k)
    end do
    call scatter_pairs(i, k1, nlist, list, n, bx, by, bz, bf, bf, acc, wl, wh, rec)
  end subroutine owner_gradh_pressure_pairs

  !> owner_pairs without AV and dA/dt (the same sums, the same bits): the factors
  !> (m_j/2) c_ij and (m_i/2) c_ij, c_ij = (POR2_i + POR2_j + 0) D_ij, are computed in the
  !> vectorised first pass with the separations, so that the scattering second pass only
  !> multiplies by the separation (VDOTS hydro 0.033 -> 0.030 s/it at 97.7k).
  subroutine owner_pressure_pairs(i, k1, k2, list, n, px, py, pz, pm, ph, pp, bx, by, bz, &
       bmj, bmi, acc, wl, wh, rec)
    integer, intent(in) :: i, k1, k2, list(*), n, wl, wh
    type(scatter_buffer), intent(inout) :: rec
    real(dp), intent(in) :: px(*), py(*), pz(*), pm(*), ph(*), pp(*)
    real(dp), intent(inout) :: bx(*), by(*), bz(*), bmj(*), bmi(*), acc(*)
    integer :: k, j, nlist
    real(dp) :: cij, halfmi, ppi
    halfmi = 0.5_dp * pm(i)
    ppi = pp(i)
    nlist = k2 - k1 + 1
    call owner_separations(i, k1, nlist, list, px, py, pz, ph(i), bx, by, bz, bmj)
    do k = 1, nlist
      j = list(k1 + k - 1)
      ! as owner_pairs: (POR2_i + POR2_j + Pi_ij) D_ij with Pi_ij = 0, then (m/2) c_ij
      cij = (ppi + pp(j) + 0.0_dp) * bmj(k)
      bmj(k) = (0.5_dp * pm(j)) * cij
      bmi(k) = halfmi * cij
    end do
    call scatter_pairs(i, k1, nlist, list, n, bx, by, bz, bmj, bmi, acc, wl, wh, rec)
  end subroutine owner_pressure_pairs

  !> The first pass of every pair loop: the separations r_i - r_j of owner i's list entries
  !> k1..k1+m-1 into bx, by, bz and D_ij = DW(u_ij)/h_i^5 into bw (hi = h_i) (no stores to shared arrays:
  !> the compiler vectorises it). The arrays are dummy arguments so that the loops run in
  !> registers (module arrays are re-read through their descriptors after every store).
  subroutine owner_separations(i, k1, m, list, px, py, pz, hi, bx, by, bz, bw)
    integer, intent(in) :: i, k1, m, list(*)
    real(dp), intent(in) :: px(*), py(*), pz(*), hi
    real(dp), intent(out) :: bx(*), by(*), bz(*), bw(*)
    integer :: k, j
    real(dp) :: xi, yi, zi, dx, dy, dz, hi2inv, hi5inv
    hi2inv = 1.0_dp / (hi * hi)
    hi5inv = hi2inv * hi2inv / hi
    xi = px(i); yi = py(i); zi = pz(i)
    do k = 1, m
      j = list(k1 + k - 1)
      dx = xi - px(j); dy = yi - py(j); dz = zi - pz(j)
      bx(k) = dx; by(k) = dy; bz(k) = dz
      bw(k) = dx*dx + dy*dy + dz*dz
    end do
    call kernel_dw_block(nkernel, m, hi2inv, hi5inv, bw)
  end subroutine owner_separations

  !> The last pass of the pressure-only loops: owner i gets -sum_k fown(k) r_k, the neighbour j
  !> of entry k gets +fnbr(k) r_k (acc(j), acc(n+j), acc(2n+j); r_k = (bx, by, bz)(k)).
  subroutine scatter_pairs(i, k1, m, list, n, bx, by, bz, fown, fnbr, acc, wl, wh, rec)
    integer, intent(in) :: i, k1, m, list(*), n, wl, wh
    real(dp), intent(in) :: bx(*), by(*), bz(*), fown(*), fnbr(*)
    real(dp), intent(inout) :: acc(*)
    !> outside the window wl..wh a contribution is recorded, in order (module threads)
    type(scatter_buffer), intent(inout) :: rec
    integer :: k, j, kw
    real(dp) :: dx, dy, dz, axi, ayi, azi
    logical :: check
    axi = 0; ayi = 0; azi = 0
    ! the list is sorted by index and never reaches past wh (but with contested windows, where
    ! what lies beyond is contested): the entries below the window come first (recorded), the
    ! rest is added directly, without a branch unless some are contested
    kw = first_in_window(list(k1:k1 + m - 1), wl)
    do k = 1, kw - 1
      j = list(k1 + k - 1)
      dx = bx(k); dy = by(k); dz = bz(k)
      axi = axi - fown(k) * dx
      ayi = ayi - fown(k) * dy
      azi = azi - fown(k) * dz
      rec%nrec = rec%nrec + 1
      rec%rec_j(rec%nrec) = j
      rec%rec_v(1, rec%nrec) = fnbr(k) * dx
      rec%rec_v(2, rec%nrec) = fnbr(k) * dy
      rec%rec_v(3, rec%nrec) = fnbr(k) * dz
    end do
    check = rec%check_contested
    do k = kw, m
      j = list(k1 + k - 1)
      dx = bx(k); dy = by(k); dz = bz(k)
      axi = axi - fown(k) * dx
      ayi = ayi - fown(k) * dy
      azi = azi - fown(k) * dz
      ! (check is the same for the whole loop: the compiler takes it out, -funswitch-loops)
      if (check) then
        if (contested(j)) then
          rec%nrec = rec%nrec + 1
          rec%rec_j(rec%nrec) = j
          rec%rec_v(1, rec%nrec) = fnbr(k) * dx
          rec%rec_v(2, rec%nrec) = fnbr(k) * dy
          rec%rec_v(3, rec%nrec) = fnbr(k) * dz
          cycle
        end if
      end if
      acc(j)       = acc(j)       + fnbr(k) * dx
      acc(n + j)   = acc(n + j)   + fnbr(k) * dy
      acc(2*n + j) = acc(2*n + j) + fnbr(k) * dz
    end do
    call add_own(acc, n, i, axi, ayi, azi, wl, wh, rec)
  end subroutine scatter_pairs

  pure logical function present_true(flag)
    logical, intent(in), optional :: flag
    present_true = .false.
    if (present(flag)) present_true = flag
  end function present_true

  subroutine ensure_work(n)
    integer, intent(in) :: n
    if (allocated(acc)) then
      if (size(acc) == 3 * n) return
      deallocate(acc, cs, fac, rgm1, heat)
    end if
    allocate(acc(3 * n), cs(n), fac(n), rgm1(n), heat(n))
  end subroutine ensure_work


  !> QGRAV on the current positions, with the box of the namelist (updated for NGR > 1);
  !> for NGRADH = 1 the kernel-softened gravity of module gravity_short.
  subroutine gravity()
    real(dp) :: box(9)
    box = [xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim]
    if (ngradh == 1) then
      ! gravity consistent with the particles (module gravity_short)
      call kernel_softened_gravity(box, npout_grav)
    else
      call qgrav(npart, x(1:npart), y(1:npart), z(1:npart), am(1:npart), ngr, box, t, &
           gx(1:npart), gy(1:npart), gz(1:npart), grpot(1:npart), npout_grav, &
           gravself /= 0, .not. quiet)
    end if
    xgrmin = box(1); xgrmax = box(2); ygrmin = box(3); ygrmax = box(4)
    zgrmin = box(5); zgrmax = box(6)
  end subroutine gravity

  include 'kernel_spline.inc'
  include 'kernel_wendland.inc'
  include 'kernel_blocks.inc'

end module forces
