!> gravity_short: the self-gravity of NGRADH = 1, softened by the SPH kernel and consistent
!> with the particles (README "Gravity of NGRADH = 1"; Price & Monaghan 2007; the mesh/pair
!> split of Hockney & Eastwood 1988 and Springel 2005, sect. 3).
!>
!> The potential energy is that of the kernel mass distributions (j /= i):
!>   W = (1/2) sum_i sum_j m_i m_j phibar_ij,  phibar_ij = (phi(r_ij, h_i) + phi(r_ij, h_j))/2,
!>   phi(r, h) = Phi(r/h)/h, Phi(q) = -M(q)/q - 4 pi int_q^2 w(s) s ds,  M(q) = 4 pi int_0^q w s^2 ds,
!> (phi = -1/r beyond 2h), with w the run's kernel (NKERNEL). It is split exactly as
!>   -1/r = phi_l(r) + phi_s(r) at every r, phi_l = -erf(r/(2 rs))/r + A + B r^2 inside
!>   r_cut = cut_in_rs rs and -1/r beyond (gravity_fft%long_range_pair; on the mesh,
!>   gravity_fft%qgrav_long), phi_s = -1/r - phi_l (-erfc(r/(2 rs))/r shifted so that its
!>   potential and force vanish at r_cut), summed over the pairs r < r_cut,
!>   dphi(r, h) = phi(r, h) + 1/r, nonzero for r < 2h: summed over the grad-h lists of module
!>   gradh (j in L(i) <=> r_ij < 2 h_i), each owner's term with its own h_i.
!> The forces are minus the gradient of this W, including the change of h_i with the positions
!> (the h of the number-density constraint: d h_i = -dh_factor_i sum_j grad_i W_ij . d r_ij):
!>   m_i a_i += G_ij r_ij,  m_j a_j -= G_ij r_ij  for j in L(i),
!>   G_ij = C_i D_ij - (m_i m_j/2) (d dphi/dr)(r_ij, h_i)/r_ij,
!>   C_i = (m_i/2) zeta_i dh_factor_i,  zeta_i = sum_{j in L(i)} m_j d dphi(r_ij, h_i)/d h_i,
!> D_ij r_ij = grad_i W(r_ij, h_i) (the kernel gradient of the pair loops), the "grad-h term" of
!> Price & Monaghan (2007, eq. 27) for our number-density h. So the semi-discrete equations
!> conserve the energy E = T + U + W exactly in a fixed box and momentum to the mesh accuracy
!> (the pair parts conserve it to round-off). A moving box (NGR = 2) changes the mesh part by
!> its error only.
!> Two-level mesh: when ejecta stretch the NGR box so that its cell is more than fine_gain times
!> the cell of a box around the bulk of the mass (choose_fine_box), a fine mesh on that box adds
!> the band phi_l(fine) - phi_l(coarse) between the particles on it (gravity_fft%qgrav_band), the
!> band of the other pairs r < r_cut(coarse) is summed directly (band_pairs), and the short-range
!> pairs use the fine split: -1/r is still split exactly, the pairs stay as few as without the
!> ejecta (the split of GADGET's two-level TreePM, Springel 2005 sect. 3).
!> Phi and Phi' are tabulated at startup on nt intervals of q by Gauss-Legendre quadrature and
!> interpolated as one cubic Hermite polynomial per interval; the force is the derivative of
!> that polynomial, so potential and force agree to round-off.
!> Parallel: the owners' pair sums (the list terms and the phi_s pairs each once, to both
!> particles; the band pairs gathered by each side) into one buffer, one sum over the ranks.
!> Run-time parameters: NGRADH (= 1 selects this module), NKERNEL, NGRAV and the box variables
!> (through qgrav_long). Constants: rs_cells, cut_in_rs, nt, ncheb, bulk_quantile, bulk_margin,
!> fine_gain.
module gravity_short
  use kinds, only: dp, pi, i8
  use, intrinsic :: iso_fortran_env, only: output_unit
  use threads, only: nthreads, tlo, thi, wlo, whi, records, scatter_buffer, ensure_records, &
       first_in_window, replay_records, thread_chunks, scatter_windows, contested, adds_directly
  use params, only: nkernel, ngr, ngrav, quiet
  use state, only: npart, t, x, y, z, am, hp, gx, gy, gz, grpot
  use parallel, only: n_lower, n_upper, sum_reduce, abort_run, is_root
  use neighbours, only: nbr_start, nbr_end, nbr_list, longest_list, list_scatter_windows, &
       reserve_records, reserve_owner_records
  use gradh, only: dh_factor
  use gravity_fft, only: qgrav_long, qgrav_band, long_range_pair, split_shift, &
       long_range_shifted
  use kernel, only: kernel_w
  implicit none
  private

  !> the split scale in mesh cells and the pair cut in units of rs (erfc(2.25) = 1.5e-3 of the
  !> Newtonian pair potential at r_cut). Measured against direct summation (README): rms force
  !> error 0.93e-3 (relaxed 1es) and 1.7e-3 (hy1 collision at t = 3), W to 2.6e-6 and 7.7e-7;
  !> rs_cells = 0.6 (2.4 times fewer pairs) gives 3.6e-3 for the star, 0.5 gives 8.3e-3.
  real(dp), parameter, public :: rs_cells = 0.8_dp
  real(dp), parameter, public :: cut_in_rs = 4.5_dp
  integer, parameter :: nt = 4096        !< table intervals on 0 <= q <= 2
  !> the largest cell grid of the pair search per dimension (far ejecta make cells larger)
  integer, parameter :: max_cells = 128

  !> the two-level mesh: the fine box leaves bulk_quantile of the mass out at each side of each
  !> axis and adds bulk_margin of its width; it is used when the coarse cell is more than
  !> fine_gain times the fine one (ejecta stretching an NGR = 2 box)
  real(dp), parameter :: bulk_quantile = 0.005_dp, bulk_margin = 0.1_dp, fine_gain = 2.5_dp
  logical :: told_two_level = .false.
  real(dp), allocatable :: bgx(:), bgy(:), bgz(:), bpot(:)
  logical, allocatable :: on_fine(:)
  logical, allocatable :: band_partner(:)   !< the particles binned in a pass of band_pairs
  real(dp), public :: rs_last = 0        !< the split scale of the last call
  integer :: table_kernel = -1           !< NKERNEL of the tables
  real(dp) :: ptab(0:nt), dptab(0:nt)    !< Phi(q_k), Phi'(q_k), q_k = 2k/nt
  real(dp), allocatable :: zeta(:), sums(:)
  integer, allocatable :: cell_start(:), cell_order(:), cell_of(:), sorted_position(:)
  real(dp), allocatable :: sorted_sums(:, :)   !< (potential, acceleration) by cell-order position
  !> the particles in cell order (short_range_pairs) and the squared separations of one run
  real(dp), allocatable :: xs(:), ys(:), zs(:), ms(:)
  integer, parameter :: ncheb = 16        !< degree of the short-range series in r^2 (|c_16| ~ 5e-16)
  real(dp) :: cheb(0:ncheb), dcheb(0:ncheb)   !< short_range_series
  logical :: series_ready = .false.

  public :: kernel_softened_gravity, softened_pair, softened_table

contains

  !> Self-gravity of NGRADH = 1 into GX, GY, GZ, GRPOT (every rank the same values) for the box
  !> `box` of module forces (updated for NGR > 1); npout: particles off the mesh. Needs the
  !> grad-h lists and dh_factor of this step (module gradh). Collective.
  subroutine kernel_softened_gravity(box, npout)
    real(dp), intent(inout) :: box(9)
    integer,  intent(out)   :: npout
    integer :: n
    real(dp) :: rs_coarse, rs_fine, fine(6)
    logical :: two_level
    n = npart
    call ensure_tables()
    call ensure_work(n)
    call qgrav_long(n, x(1:n), y(1:n), z(1:n), am(1:n), ngr, box, t, rs_cells, cut_in_rs, &
         gx(1:n), gy(1:n), gz(1:n), grpot(1:n), npout, rs_coarse, .not. quiet)
    call choose_fine_box(n, rs_coarse / rs_cells, fine, rs_fine, two_level)
    rs_last = rs_coarse
    if (two_level) then
      call qgrav_band(n, x(1:n), y(1:n), z(1:n), am(1:n), fine, rs_fine, cut_in_rs * rs_fine, &
           rs_coarse, cut_in_rs * rs_coarse, bgx, bgy, bgz, bpot, on_fine)
      gx(1:n) = gx(1:n) + bgx(1:n)
      gy(1:n) = gy(1:n) + bgy(1:n)
      gz(1:n) = gz(1:n) + bgz(1:n)
      grpot(1:n) = grpot(1:n) + bpot(1:n)
      rs_last = rs_fine
      if (.not. told_two_level .and. .not. quiet .and. is_root()) then
        write(output_unit, '(a,6es11.3)') ' GRAVITY: two-level mesh, the fine box ', fine
        told_two_level = .true.
      end if
    end if
    call owner_zeta(n)
    sums(1:7*n) = 0
    call list_terms(n)
    call short_range_pairs(n, rs_last, cut_in_rs * rs_last)
    if (two_level) call band_pairs(n, rs_fine, cut_in_rs * rs_fine, rs_coarse, &
         cut_in_rs * rs_coarse)
    call sum_reduce(sums(1:7*n))
    gx(1:n) = gx(1:n) + sums(1:n) / am(1:n) + sums(4*n+1:5*n)
    gy(1:n) = gy(1:n) + sums(n+1:2*n) / am(1:n) + sums(5*n+1:6*n)
    gz(1:n) = gz(1:n) + sums(2*n+1:3*n) / am(1:n) + sums(6*n+1:7*n)
    grpot(1:n) = grpot(1:n) + sums(3*n+1:4*n)
  end subroutine kernel_softened_gravity

  !> The fine box of the two-level mesh: per axis the bulk of the mass (bulk_interval). two_level
  !> when the coarse cell (the NGR box's, hcoarse) is more than fine_gain times the fine one;
  !> rs_fine = rs_cells times the fine cell. The same on every rank (replicated positions).
  subroutine choose_fine_box(n, hcoarse, fine, rs_fine, two_level)
    integer, intent(in) :: n
    real(dp), intent(in) :: hcoarse
    real(dp), intent(out) :: fine(6), rs_fine
    logical, intent(out) :: two_level
    real(dp) :: hfine
    call bulk_interval(n, x(1:n), fine(1), fine(2))
    call bulk_interval(n, y(1:n), fine(3), fine(4))
    call bulk_interval(n, z(1:n), fine(5), fine(6))
    hfine = maxval([fine(2) - fine(1), fine(4) - fine(3), fine(6) - fine(5)]) / &
         (real(ngrav, dp) - 2.2_dp)
    rs_fine = rs_cells * hfine
    two_level = hcoarse > fine_gain * hfine .and. hfine > 0
  end subroutine choose_fine_box

  !> One axis of choose_fine_box: the coordinates c of the particles, the interval [flo, fhi]
  !> between the mass quantiles bulk_quantile and 1 - bulk_quantile (a histogram of 1000 bins
  !> over the extent), widened by bulk_margin of its width and kept inside the extent.
  subroutine bulk_interval(n, c, flo, fhi)
    integer, intent(in) :: n
    real(dp), intent(in) :: c(n)
    real(dp), intent(out) :: flo, fhi
    integer, parameter :: nbins = 1000
    real(dp) :: hist(nbins), lo, hi, width, mtot, cum, qlo, qhi, w
    integer :: i, k
    mtot = sum(am(1:n))
    lo = minval(c)
    hi = maxval(c)
    width = max(hi - lo, tiny(1.0_dp))
    hist = 0
    do i = 1, n
      k = min(max(int((c(i) - lo) / width * nbins) + 1, 1), nbins)
      hist(k) = hist(k) + am(i)
    end do
    cum = 0
    qlo = lo
    do k = 1, nbins
      if (cum + hist(k) > bulk_quantile * mtot) exit
      cum = cum + hist(k)
      qlo = lo + real(k, dp) * width / nbins
    end do
    cum = 0
    qhi = hi
    do k = nbins, 1, -1
      if (cum + hist(k) > bulk_quantile * mtot) exit
      cum = cum + hist(k)
      qhi = lo + real(k - 1, dp) * width / nbins
    end do
    w = qhi - qlo
    flo = max(lo, qlo - bulk_margin * w)
    fhi = min(hi, qhi + bulk_margin * w)
  end subroutine bulk_interval

  !> The band pairs of the two-level mesh: phi_band = phi_l(rs_f, rc_f) - phi_l(rs_c, rc_c)
  !> (gravity_fft%long_range_pair; zero beyond rc_c) for the pairs r < rc_c that are not both on
  !> the fine mesh (on_fine), gathered by each owner: from the particles off the fine mesh
  !> (every owner), then from those on it (the owners off it). So every such pair is summed
  !> once from each side. Potential into sums(3n+1:4n), accelerations into sums(4n+1:7n).
  subroutine band_pairs(n, rsf, rcf, rsc, rcc)
    integer, intent(in) :: n
    real(dp), intent(in) :: rsf, rcf, rsc, rcc
    real(dp) :: lo(3), csize, rc2, dx, dy, dz, r, pf, dpf, pc, dpc, pot, ax, ay, az, aqf, bqf, &
         aqc, bqc
    integer :: nc(3), pass, i, ci(3), a, b, c, cc, kk, j, reach
    rc2 = rcc * rcc
    call split_shift(rsf, rcf, aqf, bqf)
    call split_shift(rsc, rcc, aqc, bqc)
    call pair_grid(n, rcc, lo, csize, nc, reach)
    do pass = 1, 2
      band_partner(1:n) = (pass == 1) .neqv. on_fine(1:n)
      call bin_particles(n, lo, csize, nc, band_partner)
      do i = n_lower, n_upper
        if (pass == 2 .and. on_fine(i)) cycle
        ci = cell_coords(x(i), y(i), z(i), lo, csize, nc)
        pot = 0; ax = 0; ay = 0; az = 0
        do c = max(ci(3) - reach, 0), min(ci(3) + reach, nc(3) - 1)
          do b = max(ci(2) - reach, 0), min(ci(2) + reach, nc(2) - 1)
            do a = max(ci(1) - reach, 0), min(ci(1) + reach, nc(1) - 1)
              cc = 1 + a + nc(1) * (b + nc(2) * c)
              do kk = cell_start(cc), cell_start(cc + 1) - 1
                j = cell_order(kk)
                if (j == i) cycle
                dx = x(i) - x(j); dy = y(i) - y(j); dz = z(i) - z(j)
                r = dx*dx + dy*dy + dz*dz
                if (r >= rc2 .or. r <= 0.0_dp) cycle
                r = sqrt(r)
                call long_range_shifted(r, rsf, rcf, aqf, bqf, pf, dpf)
                call long_range_shifted(r, rsc, rcc, aqc, bqc, pc, dpc)
                pot = pot + am(j) * (pf - pc)
                dpf = am(j) * (dpf - dpc) / r
                ax = ax - dpf * dx
                ay = ay - dpf * dy
                az = az - dpf * dz
              end do
            end do
          end do
        end do
        call add_pair_sums(n, i, pot, ax, ay, az)
      end do
    end do
  end subroutine band_pairs

  !> zeta_i of the owners (gather over their lists), then on every rank (exact sum of zeros).
  subroutine owner_zeta(n)
    integer, intent(in) :: n
    integer :: i, ii, k, j
    real(dp) :: hi, r, q, p, dp_, s
    zeta(1:n) = 0
    ! a gather: each owner writes only its own zeta (threads share the owners out)
    !$omp parallel do schedule(dynamic, 256) private(ii, hi, s, k, j, r, q, p, dp_)
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      hi = hp(i)
      s = 0
      do k = nbr_start(ii), nbr_end(ii)
        j = nbr_list(k)
        if (j == i) cycle
        r = sqrt((x(i) - x(j))**2 + (y(i) - y(j))**2 + (z(i) - z(j))**2)
        q = r / hi
        if (q >= 2.0_dp) cycle
        call softened_table(q, p, dp_)
        s = s - am(j) * (p + q * dp_)
      end do
      zeta(i) = s / (hi * hi)
    end do
    !$omp end parallel do
    call sum_reduce(zeta(1:n))
  end subroutine owner_zeta

  !> The terms of the grad-h lists: dphi (potential and force) and the grad-h term, as momenta
  !> into sums(1:3n) and potentials into sums(3n+1:4n) (owner and neighbour, header).
  subroutine list_terms(n)
    integer, intent(in) :: n
    integer :: t
    ! the owners in the chunks of module threads, each adding inside its window (the lists are
    ! sorted by index), the rest recorded and replayed in order: the same bits with any threads
    call list_scatter_windows()
    !$omp parallel do schedule(static, 1)
    do t = 0, nthreads - 1
      call chunk_terms(t)
    end do
    !$omp end parallel do
    call replay_records(sums(1:4*n), n)
  contains
    subroutine chunk_terms(t)
      integer, intent(in) :: t
      integer :: i, ii, k, j, m, k1, kw
      real(dp) :: hi, hi2inv, hi5inv, ci, r2, r, q, p, dp_, dphi, ddphi, gij, mi, ax, ay, az, &
           pot, hj
      real(dp), allocatable :: bx(:), by(:), bz(:), bw(:)
      logical :: check, direct
      allocate(bx(longest_list()), by(longest_list()), bz(longest_list()), bw(longest_list()))
      records(t)%nrec = 0
      call reserve_records(t, 4, tlo(t) - n_lower + 1, thi(t) - n_lower + 1, nbr_list)
      check = records(t)%check_contested
      do i = tlo(t), thi(t)
        ii = i - n_lower + 1
        k1 = nbr_start(ii)
        m = nbr_end(ii) - k1 + 1
        if (m < 1) cycle
        call reserve_owner_records(t, ii)
        hi = hp(i)
        mi = am(i)
        hi2inv = 1.0_dp / (hi * hi)
        hi5inv = hi2inv * hi2inv / hi
        ci = 0.5_dp * mi * zeta(i) * dh_factor(i)
        do k = 1, m
          j = nbr_list(k1 + k - 1)
          bx(k) = x(i) - x(j)
          by(k) = y(i) - y(j)
          bz(k) = z(i) - z(j)
          bw(k) = bx(k)**2 + by(k)**2 + bz(k)**2
        end do
        call kernel_dw_block(nkernel, m, hi2inv, hi5inv, bw)
        ! the entries below the window come first (the list is sorted)
        kw = first_in_window(nbr_list(k1:k1 + m - 1), wlo(t))
        ax = 0; ay = 0; az = 0; pot = 0
        do k = 1, m
          j = nbr_list(k1 + k - 1)
          if (j == i) cycle
          ! threads%adds_directly, written out: a call per pair would not be inlined across modules
          direct = (k >= kw)
          if (check .and. direct) direct = .not. contested(j)
          r2 = bx(k)**2 + by(k)**2 + bz(k)**2
          if (r2 <= 0.0_dp) cycle
          r = sqrt(r2)
          q = r / hi
          gij = ci * bw(k)
          hj = 0
          if (q < 2.0_dp) then
            call softened_table(q, p, dp_)
            dphi = (p + 1.0_dp / q) / hi
            ddphi = (dp_ - 1.0_dp / (q * q)) * hi2inv
            gij = gij - 0.5_dp * mi * am(j) * ddphi / r
            pot = pot + 0.5_dp * am(j) * dphi
            hj = 0.5_dp * mi * dphi
            if (direct) sums(3*n + j) = sums(3*n + j) + hj
          end if
          ax = ax + gij * bx(k)
          ay = ay + gij * by(k)
          az = az + gij * bz(k)
          if (direct) then
            sums(j) = sums(j) - gij * bx(k)
            sums(n + j) = sums(n + j) - gij * by(k)
            sums(2*n + j) = sums(2*n + j) - gij * bz(k)
          else
            ! (a zero potential where q >= 2: sums is never -0, so adding it changes no bit)
            records(t)%nrec = records(t)%nrec + 1
            records(t)%rec_j(records(t)%nrec) = j
            records(t)%rec_v(1:4, records(t)%nrec) = [-gij * bx(k), -gij * by(k), -gij * bz(k), hj]
          end if
        end do
        if (adds_directly(i, wlo(t), whi(t), records(t))) then
          sums(i) = sums(i) + ax
          sums(n + i) = sums(n + i) + ay
          sums(2*n + i) = sums(2*n + i) + az
          sums(3*n + i) = sums(3*n + i) + pot
        else
          records(t)%nrec = records(t)%nrec + 1
          records(t)%rec_j(records(t)%nrec) = i
          records(t)%rec_v(1:4, records(t)%nrec) = [ax, ay, az, pot]
        end if
      end do
    end subroutine chunk_terms
  end subroutine list_terms

  !> phi_s = -erfc(r/(2 rs))/r, shifted to zero force and potential at rcut, over the pairs
  !> r < rcut: the potential into sums(3n+1:4n), the accelerations into sums(4n+1:7n).
  !> Every rank bins all particles on the same grid of cells >= rcut/2 and copies them in cell
  !> order (x fastest), so that the cells a-2..a+2 of a row are one contiguous run. Each pair
  !> is taken once, by the owner of the one earlier in that order: its own row from itself on,
  !> and the later rows (b, c) within reach whose (y, z) gap is below rcut (the rows before come
  !> before it). A vectorised pass filters a run to r < rcut, then the pairs found are summed
  !> into the owner and, by position in cell order (contiguous, cache friendly), into the
  !> partner.
  !> phi_s + 1/r = G(s)/rs is smooth in s = r^2/rc^2 and comes from a Chebyshev series in s
  !> (short_range_series); the force is the derivative of that series, so potential and force
  !> stay consistent to round-off.
  !> Threads (module threads): the owners go in cell order, in contiguous ranges of positions;
  !> a range adds directly to the partners inside its window of positions (after every partner
  !> of the ranges before it) and records the rest, added afterwards range by range, so the sums
  !> are the same bits with any thread count. (Each owner's own sums go to its own particle.)
  subroutine short_range_pairs(n, rs, rcut)
    integer, intent(in) :: n
    real(dp), intent(in) :: rs, rcut
    real(dp) :: lo(3), csize
    integer :: nc(3), reach, t, p, i, ci(3), k
    integer, allocatable :: last_partner(:)
    call pair_grid(n, rcut, lo, csize, nc, reach)
    call bin_particles(n, lo, csize, nc)
    call short_range_series()
    sorted_sums(:, 1:n) = 0
    ! the owners in cell order, in nthreads contiguous ranges of positions tlo(t)..thi(t)
    ! (module threads) with about equal numbers of owners; each owner's partners lie after it,
    ! up to the end of its farthest row
    call thread_chunks(1, n)
    allocate(last_partner(n))
    k = 0
    t = 0
    tlo(0) = 1
    do p = 1, n
      i = cell_order(p)
      last_partner(p) = p
      if (i < n_lower .or. i > n_upper) cycle
      ci = cell_coords(x(i), y(i), z(i), lo, csize, nc)
      last_partner(p) = cell_start(2 + min(ci(1) + reach, nc(1) - 1) + nc(1) * &
           (min(ci(2) + reach, nc(2) - 1) + nc(2) * min(ci(3) + reach, nc(3) - 1))) - 1
      k = k + 1
      if (t < nthreads - 1 .and. int(k, i8) * nthreads > int(t + 1, i8) * (n_upper - n_lower + 1)) then
        t = t + 1
        tlo(t) = p
      end if
    end do
    tlo(t + 1:) = n + 1
    thi(0:nthreads - 2) = tlo(1:nthreads - 1) - 1
    thi(nthreads - 1) = n
    ! the windows in positions: no owner of an earlier range reaches one
    call scatter_windows(1, n, last_partner)
    !$omp parallel do schedule(static, 1)
    do t = 0, nthreads - 1
      call range_pairs(tlo(t), thi(t), wlo(t), records(t))
    end do
    !$omp end parallel do
    ! what each range added below its window, range by range in order (record j is the place
    ! of sorted_sums(1, k) in memory)
    call replay_records(sorted_sums, 1)
    do k = 1, n
      i = cell_order(k)
      call add_pair_sums(n, i, sorted_sums(1, k), sorted_sums(2, k), sorted_sums(3, k), &
           sorted_sums(4, k))
    end do
  contains
    !> The pairs of the owners at positions p1..p2; partners from the window start w1 on (no
    !> later range's window is reached) are added to sorted_sums directly, those before it
    !> recorded in rec.
    subroutine range_pairs(p1, p2, w1, rec)
      integer, intent(in) :: p1, p2, w1
      type(scatter_buffer), intent(inout) :: rec
      real(dp) :: rc2, r2, phis, dphis, ax, ay, az, pot, xi, yi, zi, mi, fx, fy, fz, inv_rc2, &
           inv_rs, gy, gz, cj, dj, bnew
      integer :: ii, ip, c, cc(3), b, k1, k2, kq, kk, nfound, jc, kw
      integer, allocatable :: fnd(:), ftmp(:)
      real(dp), allocatable :: d2(:), qx(:), qy(:), qz(:), qinv(:), qt(:), b1(:), b2(:), e1(:), &
           e2(:)
      allocate(fnd(1024), d2(1024))
      allocate(qx(1024), qy(1024), qz(1024), qinv(1024), qt(1024), b1(1024), b2(1024), &
           e1(1024), e2(1024))
      rc2 = rcut * rcut
      inv_rc2 = 1.0_dp / rc2
      inv_rs = 1.0_dp / rs
      rec%nrec = 0
      do ip = p1, p2
        ii = cell_order(ip)
        if (ii < n_lower .or. ii > n_upper) cycle
        cc = cell_coords(x(ii), y(ii), z(ii), lo, csize, nc)
        xi = x(ii); yi = y(ii); zi = z(ii)
        mi = am(ii)
        nfound = 0
        ! the rows (b, c) at or after the owner's own in cell order, within rcut in (y, z)
        do c = cc(3), min(cc(3) + reach, nc(3) - 1)
          gz = max(0.0_dp, lo(3) + real(c, dp) * csize - zi)
          do b = max(cc(2) - reach, 0), min(cc(2) + reach, nc(2) - 1)
            if (c == cc(3) .and. b < cc(2)) cycle
            gy = max(0.0_dp, lo(2) + real(b, dp) * csize - yi, yi - lo(2) - real(b + 1, dp) * csize)
            if (gy * gy + gz * gz >= rc2) cycle
            if (c == cc(3) .and. b == cc(2)) then
              k1 = ip + 1
            else
              k1 = cell_start(1 + max(cc(1) - reach, 0) + nc(1) * (b + nc(2) * c))
            end if
            k2 = cell_start(2 + min(cc(1) + reach, nc(1) - 1) + nc(1) * (b + nc(2) * c)) - 1
            if (k2 - k1 + 1 > size(d2)) then
              deallocate(d2)
              allocate(d2(2 * (k2 - k1 + 1)))
            end if
            if (nfound + k2 - k1 + 1 > size(fnd)) then
              allocate(ftmp(2 * (nfound + k2 - k1 + 1)))
              ftmp(1:nfound) = fnd(1:nfound)
              call move_alloc(ftmp, fnd)
            end if
            do kq = k1, k2
              d2(kq - k1 + 1) = (xi - xs(kq))**2 + (yi - ys(kq))**2 + (zi - zs(kq))**2
            end do
            do kq = k1, k2
              if (d2(kq - k1 + 1) < rc2) then
                nfound = nfound + 1
                fnd(nfound) = kq
              end if
            end do
          end do
        end do
        if (nfound > size(qx)) then
          deallocate(qx, qy, qz, qinv, qt, b1, b2, e1, e2)
          allocate(qx(2 * nfound), qy(2 * nfound), qz(2 * nfound), qinv(2 * nfound), &
               qt(2 * nfound), b1(2 * nfound), b2(2 * nfound), e1(2 * nfound), e2(2 * nfound))
        end if
        ! the pairs found: separations, then G(s) and G'(s) by Clenshaw's recurrence over the
        ! Chebyshev coefficients, each step one vectorised loop over the pairs
        do kk = 1, nfound
          kq = fnd(kk)
          qx(kk) = xi - xs(kq)
          qy(kk) = yi - ys(kq)
          qz(kk) = zi - zs(kq)
        end do
        do kk = 1, nfound
          r2 = qx(kk)**2 + qy(kk)**2 + qz(kk)**2
          qinv(kk) = 1.0_dp / sqrt(max(r2, tiny(1.0_dp)))
          qt(kk) = 2.0_dp * r2 * inv_rc2 - 1.0_dp
          b1(kk) = 0; b2(kk) = 0; e1(kk) = 0; e2(kk) = 0
        end do
        do jc = ncheb, 1, -1
          cj = cheb(jc)
          dj = dcheb(jc)
          do kk = 1, nfound
            bnew = cj + 2.0_dp * qt(kk) * b1(kk) - b2(kk)
            b2(kk) = b1(kk)
            b1(kk) = bnew
            bnew = dj + 2.0_dp * qt(kk) * e1(kk) - e2(kk)
            e2(kk) = e1(kk)
            e1(kk) = bnew
          end do
        end do
        ! the partners before the window come first (fnd is increasing)
        kw = first_in_window(fnd(1:nfound), w1)
        if (kw > 1) call ensure_records(rec, 4, kw - 1)
        ax = 0; ay = 0; az = 0; pot = 0
        do kk = 1, nfound
          kq = fnd(kk)
          ! the last step of Clenshaw: G = c_0 + t b_1 - b_2 (c_0 stored halved), likewise dG/dt
          phis = (cheb(0) + qt(kk) * b1(kk) - b2(kk)) * inv_rs - qinv(kk)
          ! (d phi_s/dr)/r = 2 dG/d(r^2) + 1/r^3, dG/d(r^2) = (2/rc^2) dG/dt
          dphis = 4.0_dp * inv_rc2 * inv_rs * (0.5_dp * dcheb(0) + qt(kk) * e1(kk) - e2(kk)) &
               + qinv(kk)**3
          fx = dphis * qx(kk)
          fy = dphis * qy(kk)
          fz = dphis * qz(kk)
          pot = pot + ms(kq) * phis
          ax = ax - ms(kq) * fx
          ay = ay - ms(kq) * fy
          az = az - ms(kq) * fz
          if (kk >= kw) then
            sorted_sums(1, kq) = sorted_sums(1, kq) + mi * phis
            sorted_sums(2, kq) = sorted_sums(2, kq) + mi * fx
            sorted_sums(3, kq) = sorted_sums(3, kq) + mi * fy
            sorted_sums(4, kq) = sorted_sums(4, kq) + mi * fz
          else
            rec%nrec = rec%nrec + 1
            rec%rec_j(rec%nrec) = 4 * (kq - 1) + 1
            rec%rec_v(1:4, rec%nrec) = [mi * phis, mi * fx, mi * fy, mi * fz]
          end if
        end do
        call add_pair_sums(n, ii, pot, ax, ay, az)
      end do
    end subroutine range_pairs
  end subroutine short_range_pairs

  !> The Chebyshev series of G(s) = rs (phi_s(r) + 1/r) = -rs phi_l(r) (gravity_fft%
  !> long_range_pair: the short-range pair is exactly -1/r - phi_l, shifted to zero potential and
  !> force at rc), s = r^2/rc^2 in [0, 1], t = 2s - 1: G = sum_j cheb(j) T_j(t) and
  !> dG/dt = sum_j dcheb(j) T_j(t) (dcheb(0) counted half). With rc = cut_in_rs rs, G depends on
  !> s alone (phi_l scales as 1/length), and it is an even analytic function of r (erf(x)/x =
  !> (2/sqrt(pi))(1 - x^2/3 + ...), plus A + B r^2), so the series converges fast: interpolation
  !> at ncheb+1 Chebyshev nodes, checked against phi_l at 2001 points (to 1e-12 of G(0); an
  !> error stops the run).
  subroutine short_range_series()
    real(dp) :: fk(0:ncheb), sk, tk, phil, dphil, g0, err, gval, tt
    integer :: j, k
    character(len=100) :: msg
    if (series_ready) return
    do k = 0, ncheb
      tk = cos(pi * (real(k, dp) + 0.5_dp) / real(ncheb + 1, dp))
      sk = 0.5_dp * (tk + 1.0_dp)
      call long_range_pair(cut_in_rs * sqrt(sk), 1.0_dp, cut_in_rs * (1.0_dp + epsilon(1.0_dp)), &
           phil, dphil)
      fk(k) = -phil
    end do
    do j = 0, ncheb
      cheb(j) = 0
      do k = 0, ncheb
        cheb(j) = cheb(j) + fk(k) * cos(pi * real(j, dp) * (real(k, dp) + 0.5_dp) / &
             real(ncheb + 1, dp))
      end do
      cheb(j) = cheb(j) * 2.0_dp / real(ncheb + 1, dp)
    end do
    cheb(0) = 0.5_dp * cheb(0)
    ! derivative coefficients: d_{j-1} = d_{j+1} + 2 j c_j (c_0 stored halved, d_0 doubled)
    dcheb(ncheb) = 0
    dcheb(ncheb - 1) = 2.0_dp * real(ncheb, dp) * cheb(ncheb)
    do j = ncheb - 1, 1, -1
      dcheb(j - 1) = dcheb(j + 1) + 2.0_dp * real(j, dp) * cheb(j)
    end do
    call long_range_pair(0.0_dp, 1.0_dp, cut_in_rs, phil, dphil)
    g0 = -phil
    err = 0
    do k = 0, 2000
      sk = real(k, dp) / 2000.0_dp
      tt = 2.0_dp * sk - 1.0_dp
      gval = clenshaw(cheb, cheb(0), tt)
      call long_range_pair(cut_in_rs * sqrt(sk) * (1.0_dp - epsilon(1.0_dp)), 1.0_dp, &
           cut_in_rs, phil, dphil)
      err = max(err, abs(gval + phil))
      ! dG/dt = -(rc^2/(4 r)) dphi_l/dr
      gval = clenshaw(dcheb, 0.5_dp * dcheb(0), tt)
      if (k > 0) err = max(err, abs(gval + cut_in_rs * dphil / (4.0_dp * sqrt(sk))))
    end do
    if (err > 1.0e-12_dp * g0) then
      write(msg, '(a,es10.2)') 'GRAVITY: the short-range series misses phi_l by ', err / g0
      call abort_run(trim(msg), 2)
    end if
    series_ready = .true.
  end subroutine short_range_series

  !> Particle i's potential pot and acceleration (ax, ay, az) from pairs, into the
  !> accelerations part of sums (sums(3n+i), sums(4n+i..6n+i)).
  subroutine add_pair_sums(n, i, pot, ax, ay, az)
    integer, intent(in) :: n, i
    real(dp), intent(in) :: pot, ax, ay, az
    sums(3*n + i) = sums(3*n + i) + pot
    sums(4*n + i) = sums(4*n + i) + ax
    sums(5*n + i) = sums(5*n + i) + ay
    sums(6*n + i) = sums(6*n + i) + az
  end subroutine add_pair_sums

  !> sum_j coef(j) T_j(tt) by Clenshaw's recurrence, with first standing for the j = 0 term
  !> (short_range_series' check; short_range_pairs runs the same recurrence over many pairs).
  pure real(dp) function clenshaw(coef, first, tt)
    real(dp), intent(in) :: coef(0:ncheb), first, tt
    real(dp) :: b1, b2, bn
    integer :: j
    b1 = 0
    b2 = 0
    do j = ncheb, 1, -1
      bn = coef(j) + 2.0_dp * tt * b1 - b2
      b2 = b1
      b1 = bn
    end do
    clenshaw = first + tt * b1 - b2
  end function clenshaw

  !> The cell grid of a pair search to rcut over all particles: cells of at least rcut/2 (at
  !> most max_cells per dimension, so far ejecta make them larger), its lower corner lo, nc cells
  !> per dimension and the reach in cells that covers rcut.
  subroutine pair_grid(n, rcut, lo, csize, nc, reach)
    integer, intent(in) :: n
    real(dp), intent(in) :: rcut
    real(dp), intent(out) :: lo(3), csize
    integer, intent(out) :: nc(3), reach
    real(dp) :: hi(3)
    lo = [minval(x(1:n)), minval(y(1:n)), minval(z(1:n))]
    hi = [maxval(x(1:n)), maxval(y(1:n)), maxval(z(1:n))]
    csize = max(0.5_dp * rcut, maxval(hi - lo) / real(max_cells, dp))
    nc = min(int((hi - lo) / csize) + 1, max_cells)
    reach = ceiling(rcut / csize)
  end subroutine pair_grid

  !> The cell (0-based, clamped) of a position.
  pure function cell_coords(xp, yp, zp, lo, csize, nc) result(ci)
    real(dp), intent(in) :: xp, yp, zp, lo(3), csize
    integer, intent(in) :: nc(3)
    integer :: ci(3)
    ci = min(max(int(([xp, yp, zp] - lo) / csize), 0), nc - 1)
  end function cell_coords

  !> Counting sort of all particles into the cells: cell_order(cell_start(c):cell_start(c+1)-1)
  !> are the particles of cell c in increasing index.
  subroutine bin_particles(n, lo, csize, nc, mask)
    integer, intent(in) :: n, nc(3)
    real(dp), intent(in) :: lo(3), csize
    logical, intent(in), optional :: mask(n)   !< bin only these (no sorted copies then)
    integer :: i, ncell, c, ci(3)
    integer, allocatable :: fill(:)
    ncell = nc(1) * nc(2) * nc(3)
    if (allocated(cell_start)) then
      if (size(cell_start) < ncell + 1) deallocate(cell_start)
    end if
    if (.not. allocated(cell_start)) allocate(cell_start(ncell + 1))
    allocate(fill(ncell))
    fill = 0
    do i = 1, n
      cell_of(i) = 0
      if (present(mask)) then
        if (.not. mask(i)) cycle
      end if
      ci = cell_coords(x(i), y(i), z(i), lo, csize, nc)
      c = 1 + ci(1) + nc(1) * (ci(2) + nc(2) * ci(3))
      cell_of(i) = c
      fill(c) = fill(c) + 1
    end do
    cell_start(1) = 1
    do c = 1, ncell
      cell_start(c + 1) = cell_start(c) + fill(c)
    end do
    fill = cell_start(1:ncell)
    do i = 1, n
      c = cell_of(i)
      if (c == 0) cycle
      cell_order(fill(c)) = i
      fill(c) = fill(c) + 1
    end do
    if (present(mask)) return
    sorted_position(cell_order(1:n)) = [(i, i = 1, n)]
    xs(1:n) = x(cell_order(1:n))
    ys(1:n) = y(cell_order(1:n))
    zs(1:n) = z(cell_order(1:n))
    ms(1:n) = am(cell_order(1:n))
  end subroutine bin_particles

  !> Phi(q) and Phi'(q) of the run's kernel, 0 <= q <= 2 (the cubic Hermite interpolant of the
  !> tables and its derivative).
  pure subroutine softened_table(q, p, dp_)
    real(dp), intent(in)  :: q
    real(dp), intent(out) :: p, dp_
    real(dp) :: s, tt, t2, t3, del
    integer :: k
    del = 2.0_dp / real(nt, dp)
    s = q / del
    k = min(int(s), nt - 1)
    tt = s - real(k, dp)
    t2 = tt * tt
    t3 = t2 * tt
    p = (2*t3 - 3*t2 + 1) * ptab(k) + (t3 - 2*t2 + tt) * del * dptab(k) + &
         (3*t2 - 2*t3) * ptab(k + 1) + (t3 - t2) * del * dptab(k + 1)
    dp_ = ((6*t2 - 6*tt) * (ptab(k) - ptab(k + 1))) / del + &
         (3*t2 - 4*tt + 1) * dptab(k) + (3*t2 - 2*tt) * dptab(k + 1)
  end subroutine softened_table

  !> The softened pair potential phi(r, h) and dphi/dr of the run's kernel (tests, sc_softened).
  subroutine softened_pair(r, h, phir, dphir)
    real(dp), intent(in)  :: r, h
    real(dp), intent(out) :: phir, dphir
    real(dp) :: p, dp_
    call ensure_tables()
    if (r >= 2.0_dp * h) then
      phir = -1.0_dp / r
      dphir = 1.0_dp / (r * r)
      return
    end if
    call softened_table(r / h, p, dp_)
    phir = p / h
    dphir = dp_ / (h * h)
  end subroutine softened_pair

  !> Phi(q_k), Phi'(q_k) of NKERNEL by 5-point Gauss-Legendre quadrature on every interval
  !> (exact for the cubic spline, whose joint q = 1 is a node; ~1e-16 for the Wendlands).
  subroutine ensure_tables()
    real(dp), parameter :: gx5(5) = [-0.9061798459386640_dp, -0.5384693101056831_dp, 0.0_dp, &
         0.5384693101056831_dp, 0.9061798459386640_dp]
    real(dp), parameter :: gw5(5) = [0.2369268850561891_dp, 0.4786286704993665_dp, &
         0.5688888888888889_dp, 0.4786286704993665_dp, 0.2369268850561891_dp]
    real(dp) :: del, mass(0:nt), outer(0:nt), s, wv, q0, dm, di
    integer :: k, g
    character(len=120) :: msg
    if (table_kernel == nkernel) return
    del = 2.0_dp / real(nt, dp)
    mass(0) = 0
    outer(nt) = 0
    do k = 0, nt - 1
      q0 = real(k, dp) * del
      dm = 0
      di = 0
      do g = 1, 5
        s = q0 + 0.5_dp * del * (1.0_dp + gx5(g))
        wv = kernel_w(nkernel, s)
        dm = dm + gw5(g) * wv * s * s
        di = di + gw5(g) * wv * s
      end do
      mass(k + 1) = mass(k) + 4.0_dp * pi * 0.5_dp * del * dm
      outer(k) = 4.0_dp * pi * 0.5_dp * del * di
    end do
    do k = nt - 1, 0, -1
      outer(k) = outer(k) + outer(k + 1)
    end do
    if (abs(mass(nt) - 1.0_dp) > 1.0e-12_dp) then
      write(msg, '(a,i0,a,es12.4)') 'GRAVITY: kernel NKERNEL=', nkernel, &
           ' does not integrate to one: ', mass(nt)
      call abort_run(trim(msg), 2)
    end if
    ptab(0) = -outer(0)
    dptab(0) = 0
    do k = 1, nt
      q0 = real(k, dp) * del
      ptab(k) = -mass(k) / q0 - outer(k)
      dptab(k) = mass(k) / (q0 * q0)
    end do
    ! the exact exterior values at q = 2 (the quadrature gives them to ~1e-16): dphi = 0 there
    ptab(nt) = -0.5_dp
    dptab(nt) = 0.25_dp
    table_kernel = nkernel
  end subroutine ensure_tables

  subroutine ensure_work(n)
    integer, intent(in) :: n
    if (allocated(zeta)) then
      if (size(zeta) == n) return
      deallocate(zeta, sums, cell_order, cell_of, sorted_position, sorted_sums, xs, ys, zs, ms, &
           bgx, bgy, bgz, bpot, on_fine, band_partner)
    end if
    allocate(zeta(n), sums(7 * n), cell_order(n), cell_of(n), sorted_position(n), &
         sorted_sums(4, n), xs(n), ys(n), zs(n), ms(n), bgx(n), bgy(n), bgz(n), bpot(n), &
         on_fine(n), band_partner(n))
  end subroutine ensure_work


  include 'kernel_spline.inc'
  include 'kernel_wendland.inc'
  include 'kernel_blocks.inc'

end module gravity_short
