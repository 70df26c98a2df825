!> gradh: the smoothing lengths and densities of the variational ("grad-h") SPH of NGRADH = 1
!> (README "Conservative SPH"; Springel & Hernquist 2002; Monaghan 2002; Price 2012, sect. 3;
!> Gaburov, Lombardi & Portegies Zwart 2010, App. A for the number-density form).
!>
!> Each particle's h and density are solved together, by gather over its own kernel:
!>   n_i   = sum_j W(r_ij, h_i)                       (number density, self included)
!>   rho_i = sum_j m_j W(r_ij, h_i)  [- eps m_i W(0, h_i) for the Wendland kernels, module kernel]
!>   (4 pi/3) (2 h_i)^3 n_i = NNOPT                    (the kernel-weighted neighbour number)
!> The constraint is on the NUMBER density, so unequal masses (1es) set h by the particle
!> spacing, not by the mass per volume (Gaburov et al. 2010 App. A). Differentiating it,
!>   d rho_i = sum_j (m_j - psi_i) grad_i W_ij(h_i) . d r_ij,
!>   psi_i = (h_i / (3 n_i Omega_i)) d rho_i/d h_i,   Omega_i = 1 + (h_i/(3 n_i)) d n_i/d h_i,
!> which is what the pressure force of module forces (owner_gradh_pairs) is derived from, so
!> that the Lagrangian sum m (v^2/2 - u(rho, A)) gives equations that conserve energy and
!> momentum to the accuracy of the time integration. (Equal masses: m_j - psi_i = m/Omega_i,
!> the usual grad-h factor.) A particle whose h is held at HMIN or HMAX has an h that does not
!> depend on the positions: psi_i = 0 there, and the equations stay conservative.
!>
!> The solve, per owner: the guess extrapolates the h of the last two solves linearly in time
!> (h + (h - hprev) DT/DT_last, within 20% of h: in a star near equilibrium the guess then meets
!> the tolerance at once, and one kernel pass gives rho and psi), NENE builds the lists for
!> max(h, guess)(1 + search_margin) + |guess - h| (at most HMAX), and inside NENE, block by
!> block on the separations its filter computed (solve_block), Newton-Raphson on
!> f(h) = (4 pi/3)(2h)^3 n(h) - NNOPT, safeguarded by bisection inside the bracket that the
!> iterates give (f is non-decreasing in h: each neighbour's h^3 W(r, h) = w(r/h) grows with h).
!> A guess that already meets the tolerance is kept; restart.aux keeps HPREV and DT, so a
!> restart from a dump with 8-byte reals makes the same guesses and continues bit for bit. An h
!> beyond the search radius widens that particle's search (NENE again, 26% more in radius
!> each time); an h that still cannot be found stops the run with a message naming the
!> particle, after the state is written to crash_NNNNNN.sph. The lists are then cut to
!> r_ij < 2 h_i, so that every later loop sees exactly the kernel's neighbours (NN).
!>
!> Run-time parameters: NGRADH (= 1 selects this module, density%nene_rhos), NNOPT, NKERNEL,
!> HMIN, HMAX.
module gradh
  use kinds, only: dp, pi
  use params, only: nnopt, nkernel, hmin, hmax
  use state, only: npart, nit, t, dt, x, y, z, am, hp, rho, nn, hprev, user_number
  use kernel, only: self_bias_fraction, kernel_w
  use parallel, only: n_lower, n_upper, nprocs, sum_reduce, sum_reduce_int, &
       max_reduce_int, is_root, stop_run
  use neighbours, only: nene, nbr_start, nbr_end, nbr_list, guard_total
  use dump_io, only: dump
  use timing, only: timer_push, timer_pop, ph_nene, ph_rhos
  use threads, only: nthreads, thread_id
  implicit none
  private
  public :: gradh_nene_rhos, gradh_start_run

  !> psi_i = (h_i/(3 n_i Omega_i)) d rho_i/d h_i [mass] of the last solve, every particle
  !> (0 where h is held at HMIN or HMAX); the pressure force of module forces uses it
  real(dp), allocatable, public :: psi(:)
  !> dh_factor_i = h_i/(3 n_i Omega_i) of the last solve (0 where h is held): the h of the
  !> constraint moves as d h_i = -dh_factor_i sum_j grad_i W_ij(h_i) . d r_ij; module
  !> gravity_short uses it for the grad-h term of the kernel-softened gravity
  real(dp), allocatable, public :: dh_factor(:)
  !> relative tolerance on the neighbour number: |f(h)| <= h_tolerance NNOPT, h to ~3e-7 (ten
  !> times tighter than Phantom's tolh in its Sedov test; the energy error it leaves is below
  !> 1e-6 of E per step). Tests tighten it (api sc_gradh_tolerance) to check the equations to
  !> round-off.
  real(dp), public :: h_tolerance = 1.0e-6_dp
  !> the lists are searched to 2 h (1 + search_margin) around the guess: an h that the guess
  !> misses by less (all but violent shocks) is found in one NENE
  real(dp), parameter :: search_margin = 0.04_dp
  !> the extrapolated guess stays within this factor of the last h
  real(dp), parameter :: max_extrapolation = 1.2_dp
  !> DT of the step of the last solve (0: no extrapolation: a new run, or a restart without
  !> restart.aux); with hprev (state) it is what restart.aux keeps for an exact restart
  real(dp), public :: dt_last_solve = 0
  !> a particle whose h is not bracketed widens its search by this factor (2^(1/3)) per NENE
  real(dp), parameter :: widen = 1.2599210498948732_dp
  integer, parameter :: max_widenings = 40   !< 2^(40/3) ~ 10^4 times the last h
  integer, parameter :: max_iterations = 100 !< Newton + bisection steps of one solve

  integer, parameter :: solved = 0, held = 1, needs_wider = 2, no_root = 3

  real(dp), allocatable :: hsearch(:), hold(:), hbase(:), packed(:)
  !> one owner's list in a solve: squared separations, masses, kernel values w and g
  type :: solve_scratch
    real(dp), allocatable :: r2(:), m(:), w(:), g(:)
  end type solve_scratch
  !> a scratch per thread (module threads): the solves run inside the threaded NENE filter
  type(solve_scratch), allocatable :: scratch(:)
  real(dp) :: self_weight = 0   !< eps W(0) of the Wendland self-correction (0: spline)
  integer, allocatable :: status(:)
  !> this rank's particles that widen their search in this round, and the first without a root
  !> (N + 1 - i, so that a max over the ranks finds the lowest i); solve_owner sets them
  integer :: nwide(1) = 0, key(1) = 0
  logical :: rebuild_next = .false.   !< the last solve widened: the next NENE builds afresh

contains

  !> A new run (found = .false.) or a restart with restart.aux (found: state%hprev and DT, the
  !> step of the last solve, came from it): whether the first solve may extrapolate h.
  subroutine gradh_start_run(found)
    logical, intent(in) :: found
    dt_last_solve = 0
    if (found .and. allocated(hprev)) dt_last_solve = dt
  end subroutine gradh_start_run

  !> NENE and the h-density solve of every particle (this rank's owners, then shared): HP,
  !> RHO (before the floor and POR2 of density%nene_rhos), NN and psi. Timed: the NENE calls
  !> as ph_nene, the solve as ph_rhos.
  subroutine gradh_nene_rhos(verbose)
    logical, intent(in) :: verbose
    integer :: ii, nlocal, round
    logical :: fused
    call ensure_arrays()
    self_weight = self_bias_fraction(nkernel, nnopt) * kernel_w(nkernel, 0.0_dp)
    nlocal = n_upper - n_lower + 1
    hbase(1:npart) = hp(1:npart)
    if (dt_last_solve > 0 .and. dt > 0) then
      hold(1:npart) = hp(1:npart) + (hp(1:npart) - hprev(1:npart)) * (dt / dt_last_solve)
      hold(1:npart) = min(max(hold(1:npart), hp(1:npart) / max_extrapolation), &
           hp(1:npart) * max_extrapolation)
    else
      hold(1:npart) = hp(1:npart)
    end if
    hsearch(1:npart) = max(hp(1:npart), hold(1:npart)) * (1.0_dp + search_margin) + &
         abs(hold(1:npart) - hp(1:npart))
    ! no list beyond what HMAX allows (the solve holds h there)
    if (hmax > 0) hsearch(1:npart) = min(hsearch(1:npart), hmax)
    status(1:nlocal) = needs_wider
    do round = 0, max_widenings
      call timer_push(ph_nene)
      hp(1:npart) = hsearch(1:npart)
      nwide = 0
      key = 0
      ! the solve of each block of owners runs inside NENE, right after its lists are filtered,
      ! on the squared separations the filter computed (solve_block)
      guard_total = .true.
      ! after a widening, the supersets were built for the widened radii and would be reused
      ! (and filtered) at that size for as long as nothing moves far: build them afresh once
      call nene(verbose .and. round == 0, rebuild=(round == 0 .and. rebuild_next), &
           on_block=solve_block, fused=fused, threadsafe_hook=.true.)
      guard_total = .false.
      call timer_pop()
      if (.not. fused) then
        call timer_push(ph_rhos)
        !$omp parallel do schedule(dynamic, 256)
        do ii = 1, nlocal
          call solve_listed(ii)
        end do
        !$omp end parallel do
        call timer_pop()
      end if
      hp(1:npart) = hold(1:npart)
      call timer_push(ph_rhos)
      call max_reduce_int(key)
      if (key(1) > 0) call stop_unsolved(npart + 1 - key(1), 'no h meets the constraint')
      call sum_reduce_int(nwide)
      call timer_pop()
      if (nwide(1) == 0) exit
      if (verbose .and. is_root()) write(*, '(a,i0,a)') ' GRADH: ', nwide(1), &
           ' particles search wider for h'
      if (round == max_widenings) then
        key = 0
        do ii = 1, nlocal
          if (status(ii) == needs_wider) key(1) = max(key(1), &
               npart + 1 - user_number(ii + n_lower - 1))
        end do
        call max_reduce_int(key)
        call stop_unsolved(npart + 1 - key(1), 'h is beyond 10^4 times its last value')
      end if
    end do
    call timer_push(ph_rhos)
    ! a widening NENE rebuilt the lists of the particles solved before it: cut them again
    if (round > 0) call cut_lists(nlocal)
    rebuild_next = (round > 0)
    call share_nn()
    call share_owner_values()
    hprev(1:npart) = hbase(1:npart)
    dt_last_solve = dt
    call timer_pop()
  end subroutine gradh_nene_rhos

  !> neighbours%list_block_hook: the solves of owner slots ii0..ii1 whose lists NENE has just
  !> filtered into list (r2(k - base): the squared separation of list entry k), by thread t
  !> (each owner's solve writes only its own values; the timer is the caller's in threads).
  subroutine solve_block(ii0, ii1, base, list, r2, t)
    integer, intent(in) :: ii0, ii1, base, t
    integer, intent(inout) :: list(:)
    real(dp), intent(in) :: r2(:)
    integer :: ii, k1, m
    if (nthreads == 1) call timer_push(ph_rhos)
    do ii = ii0, ii1
      if (status(ii) /= needs_wider) cycle
      k1 = nbr_start(ii)
      m = nbr_end(ii) - k1 + 1
      call grow_list_buffers(scratch(t), m)
      scratch(t)%r2(1:m) = r2(k1 - base:k1 - base + m - 1)
      call solve_owner(ii, m, list, scratch(t))
    end do
    if (nthreads == 1) call timer_pop()
  end subroutine solve_block

  !> The solve of owner slot ii (if it still needs one) with its separations computed here.
  subroutine solve_listed(ii)
    integer, intent(in) :: ii
    integer :: m, t
    if (status(ii) /= needs_wider) return
    t = thread_id()
    m = nbr_end(ii) - nbr_start(ii) + 1
    call grow_list_buffers(scratch(t), m)
    call list_separations(ii + n_lower - 1, nbr_list(nbr_start(ii):nbr_end(ii)), m, &
         scratch(t)%r2)
    call solve_owner(ii, m, nbr_list, scratch(t))
  end subroutine solve_listed

  !> Solve owner slot ii (particle i; its list list(k1:k1+m-1), complete for h <= HSEARCH(i),
  !> squared separations in sc%r2(1:m)) from the guess HOLD(i): HOLD(i) (the h of the run once
  !> NENE is done), RHO(i), psi(i), the cut list and NN(i); status(ii) = solved, held (at HMIN or
  !> HMAX), needs_wider (the root lies beyond the search: HSEARCH(i) widened) or no_root (the
  !> lowest such particle goes to key). Counts the widenings in nwide.
  subroutine solve_owner(ii, m, list, sc)
    integer, intent(in) :: ii, m
    integer, intent(inout) :: list(:)
    type(solve_scratch), intent(inout) :: sc
    integer :: i, k1, it, st, kbad
    real(dp) :: h, hlo, hhi, hup, f, fp, rhoi, drho, dhfac, hn, hs
    logical :: bracketed, lo_known
    i = ii + n_lower - 1
    k1 = nbr_start(ii)
    hs = hsearch(i)
    sc%m(1:m) = am(list(k1:k1+m-1))
    hup = hs
    if (hmax > 0) hup = min(hup, hmax)
    hlo = 0
    if (hmin > 0) hlo = hmin
    hhi = hup
    bracketed = .false.
    ! f(0+) < 0 (NNOPT exceeds the self term: input rule); f(HMIN) is not known yet
    lo_known = (hlo == 0)
    h = min(max(hold(i), hlo), hup)
    if (h <= 0) h = 0.5_dp * hup
    st = no_root
    do it = 1, max_iterations
      call evaluate(i, m, h, f, fp, rhoi, drho, dhfac, sc)
      if (abs(f) <= h_tolerance * nnopt) then
        st = solved
        exit
      end if
      if (f < 0) then
        if (h >= hup) then
          ! the root lies beyond the search radius, or HMAX holds h
          st = needs_wider
          if (hmax > 0 .and. hup >= hmax) st = held
          exit
        end if
        hlo = h
        lo_known = .true.
      else
        if (h <= hlo) then
          st = held   ! f(HMIN) > 0: HMIN holds h
          exit
        end if
        hhi = h
        bracketed = .true.
      end if
      hn = h - f / fp
      if (.not. (fp > 0 .and. hn > hlo .and. hn < hhi)) then
        if (.not. lo_known .and. hn <= hlo) then
          hn = hlo   ! test HMIN itself
        else if (bracketed) then
          hn = 0.5_dp * (hlo + hhi)
        else
          hn = hup   ! no upper bracket yet: test the edge of the search
        end if
      end if
      if (hn == h) then
        ! the bracket is exhausted in floating point: h is the root to round-off
        st = solved
        exit
      end if
      h = hn
    end do
    status(ii) = st
    if (st == needs_wider) then
      !$omp atomic update
      nwide(1) = nwide(1) + 1
      hsearch(i) = hsearch(i) * widen
      return
    else if (st == no_root) then
      ! the lowest such i of the user's numbering (a max, so that the order the threads meet
      ! them does not matter)
      kbad = npart + 1 - user_number(i)
      !$omp atomic update
      key(1) = max(key(1), kbad)
      return
    end if
    hold(i) = h
    rho(i) = rhoi
    if (st == held) then
      psi(i) = 0
      dh_factor(i) = 0
    else
      psi(i) = dhfac * drho
      dh_factor(i) = dhfac
    end if
    call cut_list(i, k1, m, 4.0_dp * h * h, list, sc%r2)
  end subroutine solve_owner

  !> Cut owner i's list (list(k1:k1+m-1), squared separations r2(1:m)) to r^2 < h4 in
  !> place, order kept (the entries cut had W = 0: no sum over the list changes); NN(i).
  subroutine cut_list(i, k1, m, h4, list, r2)
    integer, intent(in) :: i, k1, m
    real(dp), intent(in) :: h4, r2(:)
    integer, intent(inout) :: list(:)
    integer :: k, kout
    kout = k1 - 1
    do k = 1, m
      if (r2(k) < h4) then
        kout = kout + 1
        list(kout) = list(k1 + k - 1)
      end if
    end do
    nbr_end(i - n_lower + 1) = kout
    nn(i) = kout - k1 + 1
  end subroutine cut_list

  !> At h for owner i (sc%r2(1:m), sc%m(1:m): the squared separations and masses of its list):
  !> f = (4 pi/3)(2h)^3 n - NNOPT and fp = df/dh, rho_i and d rho_i/dh (the Wendland
  !> self-correction included), and dhfac = h/(3 n Omega) = h/(3 n + h dn/dh).
  subroutine evaluate(i, m, h, f, fp, rhoi, drho, dhfac, sc)
    integer, intent(in) :: i, m
    real(dp), intent(in) :: h
    real(dp), intent(out) :: f, fp, rhoi, drho, dhfac
    type(solve_scratch), intent(inout) :: sc
    real(dp), parameter :: c8 = 32.0_dp * pi / 3.0_dp
    real(dp) :: h2inv, h3inv, n, dn, self
    integer :: k
    h2inv = 1.0_dp / (h * h)
    h3inv = h2inv / h
    call kernel_w_g_block(nkernel, m, sc%r2, h2inv, sc%w, sc%g)
    n = 0; dn = 0; rhoi = 0; drho = 0
    do k = 1, m
      n = n + sc%w(k)
      dn = dn + sc%g(k)
      rhoi = rhoi + sc%m(k) * sc%w(k)
      drho = drho + sc%m(k) * sc%g(k)
    end do
    ! W = w/h^3, dW/dh = -g/h^4
    n = n * h3inv
    dn = -dn * h3inv / h
    rhoi = rhoi * h3inv
    drho = -drho * h3inv / h
    if (self_weight > 0) then
      self = self_weight * am(i) * h3inv
      rhoi = rhoi - self
      drho = drho + 3.0_dp * self / h
    end if
    f = c8 * h**3 * n - nnopt
    fp = c8 * h * h * (3.0_dp * n + h * dn)
    dhfac = h / (3.0_dp * n + h * dn)
  end subroutine evaluate

  !> r2(1:m) = |r_i - r_j|^2 over the list entries j.
  subroutine list_separations(i, list, m, r2)
    integer, intent(in) :: i, m, list(m)
    real(dp), intent(out) :: r2(:)
    integer :: k, j
    real(dp) :: dx, dy, dz
    do k = 1, m
      j = list(k)
      dx = x(i) - x(j); dy = y(i) - y(j); dz = z(i) - z(j)
      r2(k) = dx*dx + dy*dy + dz*dz
    end do
  end subroutine list_separations

  !> NN of the owners' cut lists on every rank (zeros elsewhere, then one sum).
  subroutine share_nn()
    if (nprocs <= 1) return
    nn(1:n_lower-1) = 0
    nn(n_upper+1:npart) = 0
    call sum_reduce_int(nn(1:npart))
  end subroutine share_nn

  !> Cut every owner's list to r_ij < 2 h_i in place (as cut_list, separations recomputed).
  subroutine cut_lists(nlocal)
    integer, intent(in) :: nlocal
    integer :: ii, i, k, kout, j
    real(dp) :: h4, dx, dy, dz
    do ii = 1, nlocal
      i = ii + n_lower - 1
      h4 = 4.0_dp * hp(i) * hp(i)
      kout = nbr_start(ii) - 1
      do k = nbr_start(ii), nbr_end(ii)
        j = nbr_list(k)
        dx = x(i) - x(j); dy = y(i) - y(j); dz = z(i) - z(j)
        if (dx*dx + dy*dy + dz*dz < h4) then
          kout = kout + 1
          nbr_list(kout) = j
        end if
      end do
      nbr_end(ii) = kout
      nn(i) = kout - nbr_start(ii) + 1
    end do
  end subroutine cut_lists

  !> HP, RHO, psi and dh_factor of this rank's owners to every rank (zeros elsewhere, then one
  !> sum: exact, so every rank holds the owners' bits).
  subroutine share_owner_values()
    integer :: n
    if (nprocs <= 1) return
    n = npart
    packed(1:4*n) = 0
    packed(n_lower:n_upper) = hp(n_lower:n_upper)
    packed(n + n_lower:n + n_upper) = rho(n_lower:n_upper)
    packed(2*n + n_lower:2*n + n_upper) = psi(n_lower:n_upper)
    packed(3*n + n_lower:3*n + n_upper) = dh_factor(n_lower:n_upper)
    call sum_reduce(packed(1:4*n))
    hp(1:n) = packed(1:n)
    rho(1:n) = packed(n+1:2*n)
    psi(1:n) = packed(2*n+1:3*n)
    dh_factor(1:n) = packed(3*n+1:4*n)
  end subroutine share_owner_values

  !> A particle whose h cannot be found: the state goes to crash_NNNNNN.sph (8-byte reals)
  !> and every rank stops with one line naming it (exit code 3).
  subroutine stop_unsolved(ibad, why)
    integer, intent(in) :: ibad
    character(len=*), intent(in) :: why
    character(len=32) :: fname
    character(len=512) :: msg, dmsg
    integer :: ios
    write(fname, '(a,i6.6,a)') 'crash_', nit + 1, '.sph'
    call dump(trim(fname), 8, ios, dmsg)
    write(msg, '(a,i0,a,a,a,i0,a,es15.8,a,a)') 'GRADH: particle ', ibad, ': ', why, &
         ' (NGRADH = 1) at NIT=', nit + 1, ', T=', t, '; the state is in ', trim(fname)
    if (ios /= 0) msg = trim(msg)//' (writing it failed: '//trim(dmsg)//')'
    call stop_run(msg, 3)
  end subroutine stop_unsolved

  subroutine ensure_arrays()
    if (allocated(scratch)) then
      if (size(scratch) /= nthreads) deallocate(scratch)
    end if
    if (.not. allocated(scratch)) allocate(scratch(0:nthreads - 1))
    if (allocated(hprev)) then
      if (size(hprev) /= npart) deallocate(hprev)
    end if
    if (.not. allocated(hprev)) then
      allocate(hprev(npart))
      hprev = hp(1:npart)
      dt_last_solve = 0
    end if
    if (allocated(psi)) then
      if (size(psi) == npart) return
      deallocate(psi, dh_factor, hsearch, hold, hbase, packed, status)
    end if
    allocate(psi(npart), dh_factor(npart), hsearch(npart), hold(npart), hbase(npart), &
         packed(4 * npart), status(npart))
    psi = 0
    dh_factor = 0
  end subroutine ensure_arrays

  !> The list buffers of sc hold at least `need` entries (grown by a quarter beyond, so rarely).
  subroutine grow_list_buffers(sc, need)
    type(solve_scratch), intent(inout) :: sc
    integer, intent(in) :: need
    if (allocated(sc%r2)) then
      if (size(sc%r2) >= need) return
      deallocate(sc%r2, sc%m, sc%w, sc%g)
    end if
    allocate(sc%r2(need + need / 4), sc%m(need + need / 4), sc%w(need + need / 4), &
         sc%g(need + need / 4))
  end subroutine grow_list_buffers

  include 'kernel_spline.inc'
  include 'kernel_wendland.inc'
  include 'kernel_blocks.inc'

end module gradh
