!> neighbours: neighbour lists by a cell search (NENE) and the smoothing-length
!> update (ADJUST), spec §3.
!>
!> NENE gives each owner particle i of this rank the list of all j (i itself
!> included) with |r_i - r_j|^2 < 4 h_i^2, in increasing j, as compressed rows
!> (nbr_list(nbr_start(ii):nbr_end(ii)), ii = i - n_lower + 1): indices only, ~4 bytes
!> per neighbour; the pair loops recompute the separations (no stored XIJ/YIJ/ZIJ).
!> How (README "Performance"; the original searched 27 cells of side 1.3 <h> through
!> linked lists at every call):
!> * Verlet skin. A build stores, per owner, the superset of all j within
!>   2 h_i (1 + skin); each NENE filters it to r < 2 h_i. From displacement bounds since
!>   the build (lists_reusable), an owner whose superset may miss a neighbour (it moved
!>   far, or a fast particle came near) is searched afresh at every NENE until the next
!>   build (volatile); too many of them, or of fast particles, and the lists are rebuilt.
!>   The first build of a run, and any while the lists are far longer than NNOPT, store
!>   the exact lists only (memory); the OPTHP passes only count.
!> * Builds: particles are binned into cells of 0.5 x 2 x 2 (x, y, z) times the geometric mean
!>   of h over their extent and sorted by cell (a counting sort with copies of the
!>   coordinates, so the search streams through memory); cell by cell, the candidate
!>   rows of cells within 2 chmax (1 + skin) of the cell (chmax = the largest h in it)
!>   are found once, and each owner of the cell cuts every row to its own sphere and
!>   tests the rest in a branch-free loop.
!> * Order: every row is sorted by index (sort_rows, a linear-time double transpose),
!>   so a list depends only on the neighbour set, never on when or how its superset
!>   was built: reuse changes no sum, restarts and checkpoints stay bit-exact.
!> * Threads (module threads): a build splits the cells into ranges of equal particle counts,
!>   the filter splits the owners into the threads' chunks; each thread writes its own region of
!>   the list buffer (sized from the supersets; what does not fit goes to the thread's overflow
!>   buffer and is appended afterwards), so only the places of the lists in the buffer depend on
!>   the thread count, never their contents. The row sort takes independent blocks in threads,
!>   and the hook of the filter (the density sums, the grad-h solve) runs in the thread that
!>   filtered the block, inside that thread's scatter window.
!> NNMAX (spec §3.1 step 5): the original stopped a list at NNMAX entries and
!> silently dropped the rest, which changes the physics (densities, forces, the
!> momentum balance). Here a list is never cut: it grows as far as needed, a
!> warning naming the number of particles above NNMAX and the largest list is
!> printed once per run, and NNMAX becomes a memory guard only: a list longer than
!> 10*NNMAX stops the run with a message giving the NNMAX that would allow it.
!> The cell grid always covers every particle: where the extent would need more
!> than max(2N, 4096) cells, the cell side is enlarged instead of dropping particles (the
!> original capped it at 256^3 and took outliers out of the hydrodynamics).
!>
!> ADJUST: h_i <- h_i (1 + (NNOPT/NN_i)^(1/3))/2, then the HMIN/HMAX clamps
!> (a value <= 0 switches a clamp off).
!>
!> Run-time parameters: NNOPT, NNMAX, HMIN, HMAX (module params).
module neighbours
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  use kinds, only: dp, i8
  use params, only: nnopt, nnmax, hmin, hmax, quiet
  use state, only: npart, x, y, z, hp, nn
  use parallel, only: n_lower, n_upper, sum_reduce_int, max_reduce_int, is_root, stop_run
  use threads, only: nthreads, tlo, thi, wlo, records, thread_chunks, scatter_windows, ensure_records, &
       thread_id, contested_windows, pair_loops, contested_loops
  implicit none
  private

  !> the list of owner slot ii = i - n_lower + 1 is nbr_list(nbr_start(ii):nbr_end(ii))
  integer, allocatable, public :: nbr_start(:), nbr_end(:)
  integer, allocatable, public :: nbr_list(:)    !< neighbour indices (global)
  integer, public :: nex = 0                     !< particles with more than NNMAX neighbours (last NENE)
  integer, public :: nnbig = 0                   !< the longest list of the last NENE
  !> a list longer than guard_factor*NNMAX stops the run (memory guard)
  integer, parameter, public :: guard_factor = 10
  !> .true. (NGRADH = 1, module gradh): the guard is on the lists' total, guard_factor*NNMAX
  !> per particle on average, and a single list may hold every particle. The grad-h solve gives
  !> an isolated particle (ejecta) the h at which its kernel-weighted count is NNOPT, which can
  !> reach far into a star: a long list of a few particles is physics there, not a runaway.
  logical, public :: guard_total = .false.
  logical :: warned = .false.                    !< the NNMAX warning was printed in this run

  ! particles sorted by cell (counting sort): cell c holds sorted slots cstart(c)..cstart(c+1)-1,
  ! with their indices in sidx and their coordinates copied to sx, sy, sz, so that the
  ! candidate loop streams through contiguous memory (a linked list chases one cache miss
  ! per candidate)
  integer, allocatable :: cstart(:), cfill(:), sidx(:)
  real(dp), allocatable :: sx(:), sy(:), sz(:), chmax(:)
  !> cell side (y and z) in units of the geometric mean of h: the candidates of a cell grow
  !> with it, the rows per owner (each cut to the owner's sphere) fall with it; since the
  !> rows are cut in one call per owner, 2.0 is the fastest of 1.0-2.8 (1es and 1em: NENE
  !> 10% and 17% faster than 1.2, the best of 0.7-1.5 with a call per row)
  real(dp), parameter :: cell_side = 2.0_dp
  !> cells are cell_side/x_split long in x, the direction of the rows: an owner's cut of a
  !> row then overshoots its chord by less (builds ~8% faster than cubic cells)
  integer, parameter :: x_split = 4
  ! the cell grid of the last build: origin, cell side, cells per dimension
  real(dp) :: xmin = 0, ymin = 0, zmin = 0, hh = 1, hx = 1, hx_inv = 1
  integer :: ncx = 1, ncy = 1, ncz = 1
  !> Verlet skin: a superset holds every j with r_ij < 2 h_i (1 + skin), filtered to
  !> r_ij < 2 h_i at each NENE (lists_reusable says when that is exact). 0.1: 0.15 was
  !> 12% faster (fewer builds) but took more than 1 KB per particle.
  real(dp), parameter, public :: skin = 0.1_dp
  real(dp) :: skin_now = skin                     !< the skin of the current build (0 or skin)
  !> the next build is the first of a run or after the OPTHP passes: NN of the last call
  !> does not tell how long the lists will be, so it builds exact lists only
  logical :: first_build = .true.
  !> the superset of owner slot ii, sorted by index: sup_list(sup_start(ii):sup_end(ii))
  integer, allocatable :: sup_start(:), sup_end(:), sup_list(:)
  integer, allocatable :: colstart(:)             !< scratch of sort_rows (N), zero between calls
  !> the same for each thread of a threaded sort_rows
  type :: int_array
    integer, allocatable :: a(:)
  end type int_array
  type(int_array), allocatable :: thread_cols(:)
  real(dp), allocatable :: reach_built(:)         !< 2 h_i (1 + skin) at the build
  real(dp), allocatable :: xbuilt(:), ybuilt(:), zbuilt(:)   !< positions at the build
  real(dp), allocatable :: displ(:)               !< |r - r_built| of every particle
  logical, allocatable :: volatile(:)             !< owner slot searched afresh at each NENE
  real(dp), allocatable :: cell_margin(:)         !< per build cell: min slack_i - d_i (lists_reusable)
  real(dp) :: chmax_all = 0                       !< the largest h of the last build
  integer :: built_npart = -1, built_lower = 0, built_upper = -1
  logical :: truncated = .false.                  !< a list was cut at the memory guard
  integer, public :: nbuilt = 0, nreused = 0      !< NENE calls that built / reused the lists
  integer, public :: nvolatile = 0                !< owner lists searched afresh while reusing
  !> .false.: every NENE builds afresh (tests: the results must not change by one bit)
  logical, public :: reuse_lists = .true.

  !> filter_lists hands the lists of this many owners at a time to its on_block hook
  integer, parameter :: filter_block = 256
  !> the threads' regions of the list buffers are sized for region_scale times the expected rows
  !> (tests set it small through the environment variable STARCRASH_REGION_SCALE, so that the
  !> overflow buffers are used: the lists, and every result, must not change)
  real(dp) :: region_scale = -1
  !> where the threaded filter finds the fresh lists of volatile owners (search_chunk)
  integer, allocatable :: fresh_at(:), fresh_len(:)
  !> the largest index in each owner's list (or superset), for the scatter windows of threads
  integer, allocatable :: reach(:)
  !> the lists of a thread's owners beyond its region of nbr_list (filter_chunk)
  type :: overflow_list
    integer :: n = 0                              !< entries used
    integer :: ns = 0                             !< the owner slots whose rows are in it ...
    integer, allocatable :: slots(:)              !< ... slots(1:ns)
    integer, allocatable :: list(:)
  end type overflow_list

  abstract interface
    !> Owner slots ii0..ii1 have their lists in list(nbr_start(ii):nbr_end(ii)) (nbr_list, or
    !> a thread's overflow buffer); the squared separation of entry k is r2(k - base). t: the
    !> thread (module threads) when NENE runs the hook in threads, else 0.
    subroutine list_block_hook(ii0, ii1, base, list, r2, t)
      import :: dp
      integer, intent(in) :: ii0, ii1, base, t
      integer, intent(inout) :: list(:)
      real(dp), intent(in) :: r2(:)
    end subroutine list_block_hook
  end interface

  public :: nene, adjust, neighbour_stats, reset_neighbour_warning, list_sizes, longest_list
  public :: list_block_hook, list_scatter_windows, reserve_records, reserve_owner_records, &
       invalidate_lists

contains

  !> A new run: the NNMAX warning may be printed again (once), and the first lists are
  !> built without a skin.
  subroutine reset_neighbour_warning()
    warned = .false.
    first_build = .true.
  end subroutine reset_neighbour_warning

  !> The particles are renumbered (module particle_order): the lists and supersets name the old
  !> slots, so they are freed (their memory is most of a run's) and the next NENE builds afresh
  !> (as the first NENE of a restart does).
  subroutine invalidate_lists()
    built_npart = -1
    if (allocated(nbr_list)) deallocate(nbr_list)
    if (allocated(sup_list)) deallocate(sup_list)
  end subroutine invalidate_lists

  !> NENE: build the neighbour lists of this rank's owner particles; NN on all ranks.
  !> h_passes = .true. for the OPTHP smoothing-length passes of a setup: the first guesses
  !> may give huge lists that ADJUST shrinks at once, so the memory guard only counts there.
  subroutine nene(verbose, h_passes, rebuild, on_block, fused, threadsafe_hook)
    logical, intent(in), optional :: verbose, h_passes, rebuild
    !> called by the filter of the lists for each block of owners (see filter_lists);
    !> fused = .true. when it was called for every owner (NENE filtered all lists)
    procedure(list_block_hook), optional :: on_block
    !> .true.: on_block may run in several threads at once (the filter is then threaded)
    logical, intent(in), optional :: threadsafe_hook
    logical, intent(out), optional :: fused
    real(dp) :: xmax, ymax, zmax, hbar
    integer :: i, icell, nlocal, js, guard
    integer(i8) :: nn_prev, want
    integer, allocatable :: nn_exact(:)
    integer(i8) :: ncells
    character(len=400) :: msg
    logical :: threaded, trunc1, hooked
    logical, allocatable :: trunc(:)
    integer :: it
    integer, allocatable :: cfirst(:), clast(:), rs(:), re(:)
    integer(i8) :: tot
    type(overflow_list) :: ovf1
    type(overflow_list), allocatable :: ovf(:)

    nlocal = max(0, n_upper - n_lower + 1)
    threaded = .not. present(on_block) .or. present_true(threadsafe_hook)
    if (region_scale < 0) region_scale = scale_from_environment()
    guard = guard_factor * nnmax
    if (guard_total) guard = max(guard, npart)
    ! the neighbours of the last NENE (0 before the first): the size the lists will need
    nn_prev = 0
    if (nlocal > 0) nn_prev = sum(int(nn(n_lower:n_upper), i8))
    nn(1:npart) = 0
    if (present(fused)) fused = .false.
    if (reuse_lists .and. .not. present_true(rebuild) .and. all_reusable(nlocal)) then
      call filter_lists(nlocal, on_block, threaded, hooked)
      if (present(fused)) fused = hooked
      nreused = nreused + 1
    else if (present_true(h_passes)) then
      ! OPTHP passes only need NN (ADJUST follows): count, store nothing, and let the
      ! next NENE build the lists of the final h
      skin_now = 0
      call build_lists(count_only=.true.)
      built_npart = -1
      first_build = .true.
    else if (first_build .or. nn_prev > int(1.25_dp * nnopt * nlocal, i8) .or. &
         .not. reuse_lists) then
      ! lists much longer than NNOPT (h still far from equilibrium, as in the first
      ! iterations of a setup): h changes too fast for a superset to be reused, so
      ! build the exact lists only, in place (memory: one copy of the lists)
      skin_now = 0
      ! the old lists are not needed by the build: free them first (peak memory; reusing
      ! their memory for the supersets saved page faults but raised the peak by 9 MB at
      ! 97.7k, since all of its pages are resident when a build must grow it)
      if (allocated(nbr_list)) deallocate(nbr_list)
      call build_lists(count_only=.false.)
      call sort_rows(nlocal)
      if (allocated(nbr_list)) deallocate(nbr_list)
      call move_alloc(sup_list, nbr_list)
      nbr_start = sup_start
      nbr_end = sup_end
      built_npart = -1
      first_build = .false.
      nbuilt = nbuilt + 1
    else
      skin_now = skin
      call build_lists(count_only=.false.)
      call size_lists(nlocal, nn_prev)
      call sort_rows(nlocal)
      if (truncated) then
        ! a list cut at the guard: keep the exact counts of the build
        nn_exact = nn(n_lower:n_upper)
        call filter_lists(nlocal, threaded=.true.)
        nn(n_lower:n_upper) = nn_exact
      else
        call filter_lists(nlocal, on_block, threaded, hooked)
        if (present(fused)) fused = hooked
      end if
      nbuilt = nbuilt + 1
    end if
    call sum_reduce_int(nn(1:npart))
    ! NN is now the same on every rank, so every rank takes the same decisions
    nex = count(nn(1:npart) > nnmax)
    nnbig = maxval(nn(1:npart))
    if (guard_total .and. .not. present_true(h_passes)) then
      if (sum(int(nn(1:npart), i8)) > int(guard_factor, i8) * nnmax * npart) then
        write(msg, '(a,i0,a,i0,a,i0,a,i0,a)') 'NENE: the neighbour lists hold ', &
             sum(int(nn(1:npart), i8)), ' entries, more than ', guard_factor, '*NNMAX=', &
             guard_factor * nnmax, ' per particle (the memory guard); set NNMAX >= ', &
             int(sum(int(nn(1:npart), i8)) / (int(guard_factor, i8) * npart)) + 1, &
             ' to allow it (or check HMIN/HMAX and the smoothing lengths)'
        call stop_run(msg, 3)
      end if
    else if (nnbig > guard .and. .not. present_true(h_passes)) then
      write(msg, '(a,i0,a,i0,a,i0,a,i0,a,i0,a,i0,a)') 'NENE: ', nex, &
           ' particles have more than NNMAX=', nnmax, ' neighbours and the largest list (', &
           nnbig, ') exceeds the memory guard ', guard_factor, '*NNMAX=', guard, &
           '; set NNMAX >= ', (nnbig + guard_factor - 1) / guard_factor, &
           ' to allow it (or check HMIN/HMAX and the smoothing lengths)'
      call stop_run(msg, 3)
    end if
    if (nex > 0 .and. .not. warned .and. .not. present_true(h_passes)) then
      warned = .true.
      if (is_root() .and. .not. quiet) then
        write(*, '(a,i0,a,i0,a,i0,a)') ' NENE: warning: ', nex, &
             ' particles have more than NNMAX=', nnmax, ' neighbours (largest list ', nnbig, &
             '); the lists grow, nothing is dropped (printed once per run)'
        flush(6)
      end if
    end if

    if (present(verbose)) then
      if (verbose .and. .not. quiet .and. is_root()) then
        if (nex /= 0) write(*, '(a,i10)') ' NELIST: NEX (lists longer than NNMAX)=', nex
        call print_stats()
      end if
    end if
  contains
    !> A fresh superset list for every owner: all j with r_ij < 2 h_i (1 + skin).
    subroutine build_lists(count_only)
      logical, intent(in) :: count_only
      xmin = minval(x(1:npart)); xmax = maxval(x(1:npart))
      ymin = minval(y(1:npart)); ymax = maxval(y(1:npart))
      zmin = minval(z(1:npart)); zmax = maxval(z(1:npart))
      ! the geometric mean: a few particles with very large h (the outskirts of a star)
      ! must not set the cell size of the whole grid
      hbar = exp(sum(log(hp(1:npart))) / real(npart, dp))
      hh = cell_side * hbar
      if (.not. (ieee_is_finite(xmax - xmin) .and. ieee_is_finite(ymax - ymin) .and. &
           ieee_is_finite(zmax - zmin) .and. ieee_is_finite(hh) .and. hh > 0)) then
        ! a NaN/Inf position or h (never from a validated dump; the driver checks every
        ! step): stop cleanly instead of computing cell indices from it
        call stop_run('NENE: non-finite particle positions or smoothing lengths '// &
             '(or all h = 0); cannot build the neighbour lists', 3)
      end if
      do
        ! cell counts in real arithmetic first, so that a huge extent cannot overflow INT
        hx = hh / x_split
        if ((xmax - xmin) / hx + 1 <= 1.0e6_dp .and. (ymax - ymin) / hh + 1 <= 1.0e6_dp .and. &
             (zmax - zmin) / hh + 1 <= 1.0e6_dp) then
          ncx = int((xmax - xmin) / hx) + 1
          ncy = int((ymax - ymin) / hh) + 1
          ncz = int((zmax - zmin) / hh) + 1
          ncells = int(ncx, i8) * int(ncy, i8) * int(ncz, i8)
          if (ncells <= max(2_i8 * int(npart, i8), 4096_i8)) exit
        end if
        hh = hh * 1.25_dp
      end do
      hx_inv = 1.0_dp / hx

      if (allocated(cstart)) then
        if (size(cstart) < ncells + 1) deallocate(cstart, cfill, chmax)
      end if
      if (.not. allocated(cstart)) allocate(cstart(ncells + 1), cfill(ncells), chmax(ncells))
      if (allocated(sidx)) then
        if (size(sidx) < npart) deallocate(sidx, sx, sy, sz)
      end if
      if (.not. allocated(sidx)) allocate(sidx(npart), sx(npart), sy(npart), sz(npart))
      ! counting sort by cell (within a cell in increasing index; the lists are sorted
      ! afterwards anyway); chmax = the largest h of a cell, which sets how far its
      ! particles can reach
      cfill(1:ncells) = 0
      chmax(1:ncells) = 0
      do i = 1, npart
        icell = cell_of(i)
        cfill(icell) = cfill(icell) + 1
        chmax(icell) = max(chmax(icell), hp(i))
      end do
      chmax_all = maxval(hp(1:npart))
      cstart(1) = 1
      do icell = 1, int(ncells)
        cstart(icell + 1) = cstart(icell) + cfill(icell)
      end do
      cfill(1:ncells) = cstart(1:ncells)
      do i = 1, npart
        icell = cell_of(i)
        js = cfill(icell)
        cfill(icell) = js + 1
        sidx(js) = i
        sx(js) = x(i); sy(js) = y(i); sz(js) = z(i)
      end do

      if (allocated(nbr_start)) then
        if (size(nbr_start) /= nlocal) deallocate(nbr_start, nbr_end, sup_start, sup_end, &
             reach_built)
      end if
      if (.not. allocated(nbr_start)) allocate(nbr_start(nlocal), nbr_end(nlocal), &
           sup_start(nlocal), sup_end(nlocal), reach_built(nlocal))
      if (allocated(xbuilt)) then
        if (size(xbuilt) /= npart) deallocate(xbuilt, ybuilt, zbuilt)
      end if
      if (.not. allocated(xbuilt)) allocate(xbuilt(npart), ybuilt(npart), zbuilt(npart))
      if (allocated(volatile)) then
        if (size(volatile) /= nlocal) deallocate(volatile)
      end if
      if (.not. allocated(volatile)) allocate(volatile(nlocal))
      volatile = .false.
      xbuilt = x(1:npart); ybuilt = y(1:npart); zbuilt = z(1:npart)
      built_npart = npart; built_lower = n_lower; built_upper = n_upper
      ! sup_list is rewritten from the start: size it now, without a copy, for the expected
      ! superset (the last NN, or NNOPT, times (1 + skin)^3 and 10% more), so that the
      ! build rarely grows it (a grow holds old and new copies at once: peak memory)
      want = int(1.1_dp * (1 + skin_now)**3 * max(nn_prev, int(nlocal, i8) * nnopt), i8) + 1024
      if (allocated(sup_list)) then
        if (size(sup_list, kind=i8) < want .or. 10 * size(sup_list, kind=i8) > 13 * want) &
             deallocate(sup_list)
      end if
      if (.not. allocated(sup_list)) allocate(sup_list(want))
      if (count_only .or. nthreads == 1) then
        call build_cells(1, int(ncells), count_only, guard, 0, -1, ovf1, trunc1)
        truncated = trunc1
        return
      end if
      ! threads: contiguous ranges of cells with about equal numbers of particles, each
      ! filling its own region of sup_list (overflow as in filter_lists); the rows are sorted
      ! afterwards (sort_rows), so only their places in sup_list differ from the serial build
      call thread_cells(int(ncells), cfirst, clast)
      allocate(rs(0:nthreads - 1), re(0:nthreads - 1), ovf(0:nthreads - 1), trunc(0:nthreads - 1))
      tot = 0
      do it = 0, nthreads - 1
        rs(it) = int(tot)
        tot = tot + int(region_scale * want * (cstart(clast(it) + 1) - cstart(cfirst(it))) / &
             max(npart, 1), i8) + 2048
        re(it) = int(tot)
      end do
      if (size(sup_list, kind=i8) < tot) then
        deallocate(sup_list)
        allocate(sup_list(tot))
      end if
      !$omp parallel do schedule(static, 1)
      do it = 0, nthreads - 1
        call build_cells(cfirst(it), clast(it), .false., guard, rs(it), re(it), ovf(it), trunc(it))
      end do
      !$omp end parallel do
      truncated = any(trunc)
      call append_overflow(ovf, re(nthreads - 1), sup_list, sup_start, sup_end)
    end subroutine build_lists

    logical function present_true(flag)
      logical, intent(in), optional :: flag
      present_true = .false.
      if (present(flag)) present_true = flag
    end function present_true

    !> The cell of particle i (clamped: the particle at the maximum lands in the last cell).
    integer function cell_of(ip)
      integer, intent(in) :: ip
      integer :: kq, lq, mq
      kq = min(int((x(ip) - xmin) / hx) + 1, ncx)
      lq = min(int((y(ip) - ymin) / hh) + 1, ncy)
      mq = min(int((z(ip) - zmin) / hh) + 1, ncz)
      cell_of = kq + ncx * ((lq - 1) + ncy * (mq - 1))
    end function cell_of
  end subroutine nene

  !> The supersets of the owners in cells c1..c2 of the build grid (nene's build_lists), in
  !> cell order: all j with r_ij < 2 h_i (1 + skin_now). Cell by cell: the candidate rows of a
  !> cell are the rows of cells its particles can reach (within 2 chmax (1 + skin) of the
  !> cell), found once per cell; each owner of the cell cuts every row to its own sphere and
  !> tests the slots left in a branch-free loop (owner_superset: the store is unconditional,
  !> the position advances on r < 2 h (1 + skin)). Rows go into sup_list from position p0 on:
  !> pcap < 0, the serial build (sup_list grows as needed); else the region ends at pcap and
  !> the rows that do not fit go into ovf (appended by append_overflow). count_only: only
  !> NN (the OPTHP passes). trunc: a row was cut at the memory guard.
  subroutine build_cells(c1, c2, count_only, guard, p0, pcap, ovf, trunc)
    integer, intent(in) :: c1, c2, guard, p0, pcap
    logical, intent(in) :: count_only
    type(overflow_list), intent(inout) :: ovf
    logical, intent(out) :: trunc
    integer :: icell, js, i, ii, kc, lc, mc, ncand, nrows, pos, pos0, ntrue, supcap
    real(dp) :: xi, yi, zi, h2, r2sup
    integer, allocatable :: rowl(:), rowm(:), rowk1(:), rowk2(:), rowbase(:), rowq1(:), rowq2(:)
    integer, allocatable :: count_scratch(:)
    real(dp), allocatable :: d2scratch(:)
    logical :: in_ovf
    allocate(rowl(64), rowm(64), rowk1(64), rowk2(64), rowbase(64), rowq1(64), rowq2(64))
    allocate(count_scratch(1024), d2scratch(1024))
    pos = p0
    in_ovf = .false.
    ovf%n = 0
    ovf%ns = 0
    ! past the guard a list is only counted, not kept, so memory stays bounded
    ! and the message can give the exact count (the list is then not reused)
    supcap = int(guard * (1 + skin)**3) + 1
    trunc = .false.
    do icell = c1, c2
      kc = mod(icell - 1, ncx) + 1
      lc = mod((icell - 1) / ncx, ncy) + 1
      mc = (icell - 1) / (ncx * ncy) + 1
      ncand = -1
      do js = cstart(icell), cstart(icell + 1) - 1
        i = sidx(js)
        if (i < n_lower .or. i > n_upper) cycle
        if (ncand < 0) then
          ! the cell's candidate rows; the scratch of one owner's search holds them all
          call gather_candidates()
          if (size(d2scratch) < ncand) then
            deallocate(d2scratch)
            allocate(d2scratch(ncand))
          end if
          if (count_only .and. size(count_scratch) < ncand) then
            deallocate(count_scratch)
            allocate(count_scratch(ncand))
          end if
        end if
        ii = i - n_lower + 1
        xi = sx(js); yi = sy(js); zi = sz(js)
        h2 = 4.0_dp * hp(i) * hp(i)
        r2sup = h2 * (1 + skin_now)**2
        if (count_only) then
          ! the same search into a scratch row of one owner: only its length is kept
          ntrue = 0
          call owner_superset(nrows, xi, yi, zi, h2, rowl, rowm, rowk1, rowk2, rowbase, &
               cstart, sx, sy, sz, sidx, count_scratch, ntrue, d2scratch, rowq1, rowq2)
          nn(i) = ntrue
          cycle
        end if
        if (.not. in_ovf .and. pcap >= 0 .and. pos + ncand > pcap) then
          ! the region is full: this chunk goes on in its own buffer
          in_ovf = .true.
          pos = 0
          allocate(ovf%list(max(4096, 16 * ncand)), ovf%slots(1024))
        end if
        pos0 = pos
        if (in_ovf) then
          if (pos + ncand > size(ovf%list)) call grow_int(ovf%list, pos, &
               max(pos + ncand, size(ovf%list) + size(ovf%list) / 4))
          if (ovf%ns + 1 > size(ovf%slots)) call grow_int(ovf%slots, ovf%ns, 2 * size(ovf%slots))
          ovf%ns = ovf%ns + 1
          ovf%slots(ovf%ns) = ii
          call owner_superset(nrows, xi, yi, zi, r2sup, rowl, rowm, rowk1, rowk2, rowbase, &
               cstart, sx, sy, sz, sidx, ovf%list, pos, d2scratch, rowq1, rowq2)
        else
          ! by a quarter: these lists are most of the memory per particle
          if (pos + ncand > size(sup_list)) call grow_int(sup_list, pos, &
               max(pos + ncand, size(sup_list) + size(sup_list) / 4))
          call owner_superset(nrows, xi, yi, zi, r2sup, rowl, rowm, rowk1, rowk2, rowbase, &
               cstart, sx, sy, sz, sidx, sup_list, pos, d2scratch, rowq1, rowq2)
        end if
        sup_start(ii) = pos0 + 1
        ! NN is counted by filter_lists, except for a list past the memory guard,
        ! which is counted here and cut (the run then stops unless in OPTHP)
        ntrue = pos - pos0
        if (ntrue > guard) then
          if (in_ovf) then
            ntrue = count_true(ovf%list, pos0 + 1, pos)
          else
            ntrue = count_true(sup_list, pos0 + 1, pos)
          end if
        end if
        if (ntrue > guard) then
          trunc = .true.
          pos = pos0 + min(pos - pos0, supcap)
        end if
        sup_end(ii) = pos
        nn(i) = ntrue
        reach_built(ii) = 2.0_dp * hp(i) * (1 + skin_now)
      end do
    end do
    if (in_ovf) ovf%n = pos
  contains
    !> How many entries of list(k1:k2) (the superset of owner i) are within 2 h_i.
    integer function count_true(list, k1, k2)
      integer, intent(in) :: list(:), k1, k2
      integer :: kk, jq
      count_true = 0
      do kk = k1, k2
        jq = list(kk)
        if ((xi - x(jq))**2 + (yi - y(jq))**2 + (zi - z(jq))**2 < h2) count_true = count_true + 1
      end do
    end function count_true

    !> The candidate rows of cell (kc, lc, mc): the nrows rows of cells along x (band l, m;
    !> cells rowk1..rowk2) closer than 2 chmax (1 + skin) to this cell's band. The gaps
    !> are whole cells and the reach has a round-off margin, so that a particle binned
    !> into a cell by a rounded division is never judged out of reach. ncand = the
    !> number of particles in them.
    subroutine gather_candidates()
      integer :: dcell, l, m, dk, kk1, kk2, jrow, nmax
      real(dp) :: reach, gy, gz, rem, chord
      reach = 2.0_dp * chmax(icell) * (1 + skin_now) * (1 + 1.0e-9_dp) + 1.0e-9_dp * hh
      dcell = int(reach / hh) + 1
      nmax = (2 * dcell + 1)**2
      if (size(rowl) < nmax) then
        deallocate(rowl, rowm, rowk1, rowk2, rowbase, rowq1, rowq2)
        allocate(rowl(nmax), rowm(nmax), rowk1(nmax), rowk2(nmax), rowbase(nmax), rowq1(nmax), &
             rowq2(nmax))
      end if
      ncand = 0
      nrows = 0
      do m = max(1, mc - dcell), min(ncz, mc + dcell)
        gz = max(0, abs(m - mc) - 1) * hh
        do l = max(1, lc - dcell), min(ncy, lc + dcell)
          gy = max(0, abs(l - lc) - 1) * hh
          rem = reach * reach - gy * gy - gz * gz
          if (rem <= 0) cycle
          chord = sqrt(rem)
          dk = int(chord / hx) + 1
          kk1 = max(1, kc - dk)
          kk2 = min(ncx, kc + dk)
          jrow = kk1 + ncx * ((l - 1) + ncy * (m - 1))
          if (cstart(jrow + (kk2 - kk1) + 1) == cstart(jrow)) cycle
          nrows = nrows + 1
          rowl(nrows) = l; rowm(nrows) = m
          rowk1(nrows) = kk1; rowk2(nrows) = kk2; rowbase(nrows) = jrow
          ncand = ncand + cstart(jrow + (kk2 - kk1) + 1) - cstart(jrow)
        end do
      end do
    end subroutine gather_candidates
  end subroutine build_cells

  !> Contiguous ranges cfirst(t)..clast(t) of the ncells build cells, one per thread, with
  !> about equal numbers of particles (by the counting sort's cstart).
  subroutine thread_cells(ncells, cfirst, clast)
    integer, intent(in) :: ncells
    integer, allocatable, intent(out) :: cfirst(:), clast(:)
    integer :: t, c
    integer(i8) :: target
    allocate(cfirst(0:nthreads - 1), clast(0:nthreads - 1))
    c = 0
    do t = 0, nthreads - 1
      cfirst(t) = c + 1
      if (t == nthreads - 1) then
        c = ncells
      else
        target = int(npart, i8) * (t + 1) / nthreads
        do while (c < ncells)
          if (cstart(c + 1) - 1 >= target) exit
          c = c + 1
        end do
      end if
      clast(t) = c
    end do
  end subroutine thread_cells

  !> Append to list(pos+1:) the particles of every candidate row of the current cell
  !> (rows 1..nrows: bands rl, rm, cells rk1..rk2, first cell rbase) closer than sqrt(rr)
  !> to the owner at (xi, yi, zi): each row is cut to the owner's sphere (the band gap
  !> and the chord, with margins of 1e-9 cell: binning rounds; 1/hx as a product, whose
  !> rounding is far below that margin for cell counts < 1e6), then its slots are tested in
  !> a branch-free loop (every index is stored, pos advances only for a hit; list must have
  !> room for all candidates of the cell). One call per owner with the arrays as dummy
  !> arguments: the loops then run in registers (module arrays are re-read through their
  !> descriptors after every store), which made builds 15% faster than a call per row.
  !> Each stage is its own loop so that the arithmetic vectorises: the cuts of all rows
  !> (qa, qb: the cells kept; scratch of nrows), then per row the squared distances (d2:
  !> scratch of the row's length), then the branch-free append (builds 15% faster than
  !> one fused loop, which the append kept scalar; the same lists).
  subroutine owner_superset(nrows, xi, yi, zi, rr, rl, rm, rk1, rk2, rbase, cst, px, py, pz, &
       idx, list, pos, d2, qa, qb)
    integer, intent(in) :: nrows
    real(dp), intent(in) :: xi, yi, zi, rr
    integer, intent(in) :: rl(*), rm(*), rk1(*), rk2(*), rbase(*), cst(*), idx(*)
    real(dp), intent(in) :: px(*), py(*), pz(*)
    integer, intent(inout) :: list(*), pos
    real(dp), intent(inout) :: d2(*)
    integer, intent(inout) :: qa(*), qb(*)
    integer :: k, js, p, q1, q2, j1, j2
    real(dp) :: dx, dy, dz, ey, ez, rm2, ch, eps, x0, y0, z0, side, inv
    p = pos
    side = hh; inv = hx_inv; x0 = xmin; y0 = ymin; z0 = zmin
    eps = 1.0e-9_dp * side
    ! the cut of every row first (a loop without stores to shared arrays: vectorised),
    ! then the candidates of the rows left
    do k = 1, nrows
      ey = max(0.0_dp, y0 + (rl(k) - 1) * side - yi, yi - (y0 + rl(k) * side))
      ez = max(0.0_dp, z0 + (rm(k) - 1) * side - zi, zi - (z0 + rm(k) * side))
      ey = max(0.0_dp, ey - eps)
      ez = max(0.0_dp, ez - eps)
      rm2 = rr * (1 + 1.0e-9_dp) - ey * ey - ez * ez
      ch = sqrt(max(rm2, 0.0_dp)) + eps
      qa(k) = max(rk1(k), int((xi - ch - x0) * inv) + 1)
      qb(k) = merge(min(rk2(k), int((xi + ch - x0) * inv) + 1), -1, rm2 > 0)
    end do
    do k = 1, nrows
      q1 = qa(k)
      q2 = qb(k)
      if (q2 < q1) cycle
      j1 = cst(rbase(k) + (q1 - rk1(k)))
      j2 = cst(rbase(k) + (q2 - rk1(k)) + 1) - 1
      do js = j1, j2
        dx = xi - px(js); dy = yi - py(js); dz = zi - pz(js)
        d2(js - j1 + 1) = dx*dx + dy*dy + dz*dz
      end do
      do js = j1, j2
        list(p + 1) = idx(js)
        p = p + merge(1, 0, d2(js - j1 + 1) < rr)
      end do
    end do
    pos = p
  end subroutine owner_superset

  !> Enlarge buf to newcap entries, keeping the first nkeep.
  pure subroutine grow_int(buf, nkeep, newcap)
    integer, allocatable, intent(inout) :: buf(:)
    integer, intent(in) :: nkeep, newcap
    integer, allocatable :: tmp(:)
    allocate(tmp(newcap))
    tmp(1:nkeep) = buf(1:nkeep)
    call move_alloc(tmp, buf)
  end subroutine grow_int

  !> lists_reusable on every rank: one rank that builds makes all build (they would
  !> otherwise wait for it in the next all-reduce, and the builds would drift apart).
  logical function all_reusable(nlocal) result(ok)
    integer, intent(in) :: nlocal
    integer :: flag(1)
    flag(1) = 0
    if (.not. lists_reusable(nlocal)) flag(1) = 1
    call max_reduce_int(flag)
    ok = (flag(1) == 0)
  end function all_reusable

  !> Whether the supersets of the last build can serve this NENE; owners whose superset
  !> may miss a neighbour are marked volatile and searched afresh (search_owner) at every
  !> NENE until the next build. With d = displacement since the build, for owner i and any
  !> j: |r_ij(built)| <= |r_ij| + d_i + d_j. So a neighbour j (r_ij < 2 h_i) is in the
  !> superset (r_ij(built) < R_i = 2 h_i(built)(1 + skin)) when d_i + d_j <= R_i - 2 h_i.
  !> * Slow particles (d_j <= tau, tau = half the smallest slack R_i - 2 h_i): covered
  !>   for every owner with d_i + tau <= R_i - 2 h_i; the others are volatile.
  !> * Fast particles (d_j > tau, few): each is looked up among the owners around it in
  !>   the build grid (fast_particle_check); an owner that has it as a neighbour but not
  !>   in its superset becomes volatile.
  !> Too many fast particles (N/10) or volatile owners (1/20 of them), an h grown through
  !> its skin (no slack left), or a wide lookup: rebuild. A relative margin of 1e-10 covers round-off. Local to a rank.
  logical function lists_reusable(nlocal) result(ok)
    integer, intent(in) :: nlocal
    integer :: i, ii, nfast, nvol, c, js
    real(dp) :: dmax, tau, slack, m
    ok = .false.
    if (built_npart /= npart .or. built_lower /= n_lower .or. built_upper /= n_upper) return
    if (truncated .or. .not. allocated(sup_start)) return
    if (size(nbr_start) /= nlocal) return
    if (allocated(displ)) then
      if (size(displ) /= npart) deallocate(displ)
    end if
    if (.not. allocated(displ)) allocate(displ(npart))
    displ = sqrt((x(1:npart) - xbuilt)**2 + (y(1:npart) - ybuilt)**2 + (z(1:npart) - zbuilt)**2)
    dmax = maxval(displ)
    ! the plain bound first: the largest displacement of all as d_j
    ok = .true.
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      if (volatile(ii)) cycle
      if (2.0_dp * hp(i) + displ(i) + dmax > reach_built(ii) * (1 - 1.0e-10_dp)) then
        ok = .false.
        exit
      end if
    end do
    if (ok) return
    ! slow and fast particles
    tau = huge(1.0_dp)
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      tau = min(tau, reach_built(ii) * (1 - 1.0e-10_dp) - 2.0_dp * hp(i))
    end do
    tau = 0.5_dp * tau
    if (tau <= 0) return
    nfast = count(displ > tau)
    if (nfast > max(64, npart / 10)) return
    nvol = 0
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      slack = reach_built(ii) * (1 - 1.0e-10_dp) - 2.0_dp * hp(i)
      if (displ(i) + tau > slack) volatile(ii) = .true.
      if (volatile(ii)) nvol = nvol + 1
    end do
    if (nvol > max(16, nlocal / 20)) return
    ! the margin of each build cell: the smallest slack_i - d_i of its (non-volatile)
    ! owners; every owner of a cell with margin >= d_j has a fast j, if a neighbour, in
    ! its superset (r_ij(built) <= r_ij + d_i + d_j < 2 h_i + slack_i), so the check
    ! of j skips that cell
    if (allocated(cell_margin)) then
      if (size(cell_margin) < ncx * ncy * ncz) deallocate(cell_margin)
    end if
    if (.not. allocated(cell_margin)) allocate(cell_margin(ncx * ncy * ncz))
    do c = 1, ncx * ncy * ncz
      m = huge(1.0_dp)
      do js = cstart(c), cstart(c + 1) - 1
        i = sidx(js)
        if (i < n_lower .or. i > n_upper) cycle
        ii = i - n_lower + 1
        if (volatile(ii)) cycle
        m = min(m, reach_built(ii) * (1 - 1.0e-10_dp) - 2.0_dp * hp(i) - displ(i))
      end do
      cell_margin(c) = m
    end do
    ! the fast particles in threads: each marks owners volatile (only ever .true., so the set
    ! marked does not depend on the order)
    ok = .true.
    !$omp parallel do schedule(dynamic, 64) reduction(.and.:ok)
    do i = 1, npart
      if (displ(i) > tau) then
        if (.not. fast_particle_check(i)) ok = .false.
      end if
    end do
    !$omp end parallel do
    if (.not. ok) return
    nvol = count(volatile(1:nlocal))
    ok = (nvol <= max(16, nlocal / 20))
  end function lists_reusable

  !> For a fast particle j: every owner i of this rank that is not volatile and has j as a
  !> neighbour (r_ij < 2 h_i) but not in its superset becomes volatile. Such an owner was
  !> binned at the build within 2 h_i + d_i < R_i <= 2 chmax (1 + skin) = rmax of r_j, so
  !> the rows of the build grid cut to the sphere of radius rmax around r_j hold them all;
  !> the candidates stream through the sorted build positions (sx, sy, sz). Membership of
  !> j in the superset of i is the build's own test, r_ij(built) < R_i, recomputed from the
  !> build positions; a pair within 1e-9 of R_i (where the build's rounding decides) is
  !> looked up in the sorted superset instead. .false. when the lookup would be too wide
  !> (then the lists are rebuilt).
  logical function fast_particle_check(j) result(ok)
    integer, intent(in) :: j
    integer :: l, m, k1, k2, l0, m0, dc, js, i, ii, base, c
    real(dp) :: gy_, gz_, rmax, rmax2, ch, xj, yj, zj, dx, dy, dz, rb2, rr, dj
    logical :: vol
    ok = .false.
    rmax = 2.0_dp * chmax_all * (1 + skin) * (1 + 1.0e-9_dp) + 1.0e-9_dp * hh
    dc = int(rmax / hh) + 1
    if (dc > 4) return
    ok = .true.
    rmax2 = rmax * rmax
    xj = x(j); yj = y(j); zj = z(j)
    dj = displ(j)
    l0 = min(max(int((yj - ymin) / hh) + 1, 1), ncy)
    m0 = min(max(int((zj - zmin) / hh) + 1, 1), ncz)
    do m = max(1, m0 - dc), min(ncz, m0 + dc)
      gz_ = max(0.0_dp, zmin + (m - 1) * hh - zj, zj - (zmin + m * hh))
      do l = max(1, l0 - dc), min(ncy, l0 + dc)
        gy_ = max(0.0_dp, ymin + (l - 1) * hh - yj, yj - (ymin + l * hh))
        if (gy_ * gy_ + gz_ * gz_ >= rmax2) cycle
        ch = sqrt(rmax2 - gy_ * gy_ - gz_ * gz_) + 1.0e-9_dp * hh
        k1 = max(1, int((xj - ch - xmin) / hx) + 1)
        k2 = min(ncx, int((xj + ch - xmin) / hx) + 1)
        if (k2 < k1) cycle
        base = ncx * ((l - 1) + ncy * (m - 1))
        do c = k1 + base, k2 + base
          if (dj <= cell_margin(c)) cycle
          do js = cstart(c), cstart(c + 1) - 1
            dx = sx(js) - xj; dy = sy(js) - yj; dz = sz(js) - zj
            if (dx*dx + dy*dy + dz*dz >= rmax2) cycle
            i = sidx(js)
            if (i < n_lower .or. i > n_upper) cycle
            ii = i - n_lower + 1
            !$omp atomic read
            vol = volatile(ii)
            if (vol) cycle
            dx = x(i) - xj; dy = y(i) - yj; dz = z(i) - zj
            if (dx*dx + dy*dy + dz*dz >= 4.0_dp * hp(i) * hp(i)) cycle
            ! j is a neighbour of i now: is it in the superset of i?
            dx = sx(js) - xbuilt(j); dy = sy(js) - ybuilt(j); dz = sz(js) - zbuilt(j)
            rb2 = dx*dx + dy*dy + dz*dz
            rr = reach_built(ii) * reach_built(ii)
            if (rb2 < rr * (1 - 1.0e-9_dp)) cycle
            if (rb2 <= rr * (1 + 1.0e-9_dp)) then
              if (in_sorted(sup_list, sup_start(ii), sup_end(ii), j)) cycle
            end if
            !$omp atomic write
            volatile(ii) = .true.
          end do
        end do
      end do
    end do
  end function fast_particle_check

  !> Whether key is in the increasing list(k1:k2) (binary search).
  pure logical function in_sorted(list, k1, k2, key)
    integer, intent(in) :: list(:), k1, k2, key
    integer :: lo, hi, mid
    lo = k1
    hi = k2
    in_sorted = .false.
    do while (lo <= hi)
      mid = lo + (hi - lo) / 2
      if (list(mid) == key) then
        in_sorted = .true.
        return
      else if (list(mid) < key) then
        lo = mid + 1
      else
        hi = mid - 1
      end if
    end do
  end function in_sorted

  !> The list of a volatile owner i by a direct search at the current positions: every
  !> particle is within d_max of its build position, so the cells of the build grid within
  !> 2 h_i + d_max of r_i hold all its neighbours; written in increasing index at
  !> buf(pos+1:), pos advanced (buf grows as needed).
  subroutine search_owner(i, dmax, buf, pos)
    integer, intent(in) :: i
    real(dp), intent(in) :: dmax
    integer, allocatable, intent(inout) :: buf(:)
    integer, intent(inout) :: pos
    integer :: k1, k2, l, m, js, j, p0, jj, kk, key
    real(dp) :: rs2, h2, gy_, gz_, rem, ch, dx, dy, dz, rsearch
    rsearch = (2.0_dp * hp(i) + dmax) * (1 + 1.0e-9_dp) + 1.0e-9_dp * hh
    rs2 = rsearch * rsearch
    h2 = 4.0_dp * hp(i) * hp(i)
    p0 = pos
    do m = max(1, int((z(i) - rsearch - zmin) / hh) + 1), min(ncz, int((z(i) + rsearch - zmin) / hh) + 1)
      gz_ = max(0.0_dp, zmin + (m - 1) * hh - z(i), z(i) - (zmin + m * hh))
      do l = max(1, int((y(i) - rsearch - ymin) / hh) + 1), min(ncy, int((y(i) + rsearch - ymin) / hh) + 1)
        gy_ = max(0.0_dp, ymin + (l - 1) * hh - y(i), y(i) - (ymin + l * hh))
        rem = rs2 - gy_ * gy_ - gz_ * gz_
        if (rem <= 0) cycle
        ch = sqrt(rem) + 1.0e-9_dp * hh
        k1 = max(1, int((x(i) - ch - xmin) / hx) + 1)
        k2 = min(ncx, int((x(i) + ch - xmin) / hx) + 1)
        if (k2 < k1) cycle
        do js = cstart(k1 + ncx * ((l - 1) + ncy * (m - 1))), &
             cstart(k2 + ncx * ((l - 1) + ncy * (m - 1)) + 1) - 1
          j = sidx(js)
          dx = x(i) - x(j); dy = y(i) - y(j); dz = z(i) - z(j)
          if (dx*dx + dy*dy + dz*dz < h2) then
            if (pos + 1 > size(buf)) call grow_int(buf, pos, size(buf) + size(buf) / 8 + 1024)
            pos = pos + 1
            buf(pos) = j
          end if
        end do
      end do
    end do
    ! increasing index, as every list (insertion sort: one short list)
    do jj = p0 + 2, pos
      key = buf(jj)
      kk = jj - 1
      do while (kk > p0)
        if (buf(kk) <= key) exit
        buf(kk + 1) = buf(kk)
        kk = kk - 1
      end do
      buf(kk + 1) = key
    end do
  end subroutine search_owner

  !> The neighbour lists from the supersets: each owner's j with r_ij < 2 h_i, in
  !> increasing index (the supersets are sorted), into nbr_list; NN_i = their number.
  !> Branch-free: every j is stored and the position advances only for a neighbour.
  !> The order depends only on the neighbour set, not on when the superset was built, so
  !> reusing lists changes no sum: results are the same bits as with fresh lists.
  !> on_block (RHOS, density%nene_rhos): called after every block of filter_block owners
  !> with the squared separations of their lists, while the block's data are in cache.
  !> threaded (the hook may run in several threads at once): the owners go in the chunks of
  !> module threads, each thread filling its own region of nbr_list (sized from the supersets;
  !> a chunk that outgrows it goes on in a buffer of its own, appended afterwards), so each
  !> list holds the same entries as the serial filter's, only its place in nbr_list differs.
  subroutine filter_lists(nlocal, on_block, threaded, hooked)
    integer, intent(in) :: nlocal
    procedure(list_block_hook), optional :: on_block
    logical, intent(in) :: threaded
    !> whether on_block was called for every owner
    logical, intent(out), optional :: hooked
    integer :: t, ii, longest
    integer, allocatable :: nvol_chunk(:)
    integer(i8) :: total, sup_chunk
    integer, allocatable :: rstart(:), rend(:)
    type(overflow_list), allocatable :: ovf(:), pool(:)
    real(dp) :: dmax
    logical :: useful
    dmax = 0
    useful = .true.
    if (present(hooked)) hooked = present(on_block)
    if (any(volatile(1:nlocal))) dmax = maxval(displ)
    allocate(nvol_chunk(0:nthreads - 1))
    if (nthreads == 1 .or. .not. threaded) then
      if (.not. allocated(nbr_list)) allocate(nbr_list(max(1, nlocal) * (nnopt + 8)))
      allocate(ovf(0:0), pool(0:0))
      call filter_chunk(0, n_lower, n_upper, 0, -1, dmax, ovf(0), pool(0), nvol_chunk(0), &
           .true., on_block)
      nvolatile = nvolatile + nvol_chunk(0)
      return
    end if
    call thread_chunks(n_lower, n_upper)
    allocate(rstart(0:nthreads - 1), rend(0:nthreads - 1), ovf(0:nthreads - 1), pool(0:nthreads - 1))
    ! the volatile owners first, each thread those of its chunk: their fresh lists bound the
    ! windows and size the regions like the supersets of the others
    if (allocated(fresh_at)) then
      if (size(fresh_at) /= nlocal) deallocate(fresh_at, fresh_len)
    end if
    if (.not. allocated(fresh_at)) allocate(fresh_at(nlocal), fresh_len(nlocal))
    !$omp parallel do schedule(static, 1)
    do t = 0, nthreads - 1
      call search_chunk(tlo(t), thi(t), dmax, pool(t))
    end do
    !$omp end parallel do
    ! each chunk's region: its supersets' expected true part, plus the longest superset row
    ! (the branch-free filter stores a whole row ahead of its count)
    longest = 0
    do ii = 1, nlocal
      longest = max(longest, sup_end(ii) - sup_start(ii) + 1)
      if (volatile(ii)) longest = max(longest, fresh_len(ii))
    end do
    total = 0
    do t = 0, nthreads - 1
      sup_chunk = 0
      do ii = tlo(t) - n_lower + 1, thi(t) - n_lower + 1
        if (volatile(ii)) then
          sup_chunk = sup_chunk + int(fresh_len(ii) * (1 + skin_now)**3)
        else
          sup_chunk = sup_chunk + (sup_end(ii) - sup_start(ii) + 1)
        end if
      end do
      rstart(t) = int(total)
      total = total + int(region_scale * 1.1_dp * sup_chunk / (1 + skin_now)**3, i8) + longest + 1024
      rend(t) = int(total)
    end do
    if (allocated(nbr_list)) then
      if (size(nbr_list, kind=i8) < total) deallocate(nbr_list)
    end if
    if (.not. allocated(nbr_list)) allocate(nbr_list(total))
    if (present(on_block)) then
      ! the scatter windows of the hook's sums, from the supersets (a list is part of its
      ! superset) and the fresh lists
      call sized_reach(nlocal)
      do ii = 1, nlocal
        if (volatile(ii)) then
          reach(ii) = pool_last(ii)
        else
          reach(ii) = sup_list(sup_end(ii))
        end if
      end do
      call scatter_windows(n_lower, npart, reach(1:nlocal), useful)
    end if
    ! where the windows would record most sums (particles in random memory order) only the
    ! lists are filtered, and the caller sums them without the hook (hooked = .false.)
    !$omp parallel do schedule(static, 1)
    do t = 0, nthreads - 1
      call filter_chunk(t, tlo(t), thi(t), rstart(t), rend(t), dmax, ovf(t), pool(t), &
           nvol_chunk(t), useful, on_block)
    end do
    !$omp end parallel do
    if (present(hooked)) hooked = useful .and. present(on_block)
    nvolatile = nvolatile + sum(nvol_chunk(0:nthreads - 1))
    call append_overflow(ovf, rend(nthreads - 1), nbr_list, nbr_start, nbr_end)
  contains
    !> The largest index in the fresh list of volatile owner slot ii (sorted: its last).
    integer function pool_last(ii)
      integer, intent(in) :: ii
      integer :: tt
      do tt = 0, nthreads - 1
        if (ii + n_lower - 1 <= thi(tt)) exit
      end do
      pool_last = pool(tt)%list(fresh_at(ii) + fresh_len(ii))
    end function pool_last
  end subroutine filter_lists

  !> The fresh lists (search_owner) of the volatile owners among i1..i2 into pool, owner slot
  !> ii's at pool%list(fresh_at(ii) + 1 : fresh_at(ii) + fresh_len(ii)).
  subroutine search_chunk(i1, i2, dmax, pool)
    integer, intent(in) :: i1, i2
    real(dp), intent(in) :: dmax
    type(overflow_list), intent(inout) :: pool
    integer :: i, ii, pos
    pos = 0
    do i = i1, i2
      ii = i - n_lower + 1
      if (.not. volatile(ii)) cycle
      if (.not. allocated(pool%list)) allocate(pool%list(4096))
      fresh_at(ii) = pos
      call search_owner(i, dmax, pool%list, pos)
      fresh_len(ii) = pos - fresh_at(ii)
    end do
    pool%n = pos
  end subroutine search_chunk

  !> The lists of owners i1..i2 (thread t) into nbr_list from position p0 on; pcap < 0: the
  !> serial filter (nbr_list grows as needed), else the region ends at pcap and the lists
  !> that do not fit go into ovf. nvol = the volatile owners searched afresh.
  subroutine filter_chunk(t, i1, i2, p0, pcap, dmax, ovf, pool, nvol, use_hook, on_block)
    integer, intent(in) :: t, i1, i2, p0, pcap
    real(dp), intent(in) :: dmax
    type(overflow_list), intent(inout) :: ovf
    !> pcap >= 0: the fresh lists of the chunk's volatile owners (search_chunk), owner slot ii's
    !> at pool%list(fresh_at(ii) + 1 : fresh_at(ii) + fresh_len(ii))
    type(overflow_list), intent(in) :: pool
    integer, intent(out) :: nvol
    logical, intent(in) :: use_hook      !< .false.: on_block is not called
    procedure(list_block_hook), optional :: on_block
    integer :: i, ii, ii0, jj, j, pos, base, need, rowlen, nfresh
    logical :: in_ovf, hook
    real(dp) :: xi, yi, zi, h2, dx, dy, dz
    real(dp), allocatable :: r2b(:)
    allocate(r2b(filter_block * (nnopt + 8) * 2))
    hook = use_hook .and. present(on_block)
    nvol = 0
    pos = p0
    in_ovf = .false.
    ovf%n = 0
    ovf%ns = 0
    ii0 = i1 - n_lower + 1
    base = pos
    do i = i1, i2
      ii = i - n_lower + 1
      rowlen = sup_end(ii) - sup_start(ii) + 1
      if (volatile(ii) .and. pcap >= 0) rowlen = fresh_len(ii)
      if (pcap >= 0 .and. .not. in_ovf) then
        ! the next list may not fit the region: hand the block so far to the hook, then go
        ! on in the overflow buffer
        if (pos + rowlen > pcap) then
          if (hook .and. ii > ii0) call on_block(ii0, ii - 1, base, nbr_list, r2b, t)
          in_ovf = .true.
          pos = 0
          ii0 = ii
          base = 0
          if (.not. allocated(ovf%list)) allocate(ovf%list(max(1024, 2 * rowlen)), ovf%slots(1024))
        end if
      end if
      if (in_ovf) then
        if (ovf%ns + 1 > size(ovf%slots)) call grow_int(ovf%slots, ovf%ns, 2 * size(ovf%slots))
        ovf%ns = ovf%ns + 1
        ovf%slots(ovf%ns) = ii
      end if
      ! without a hook the squared separations are scratch of one owner
      if (.not. hook) base = pos
      if (volatile(ii)) then
        nvol = nvol + 1
        nbr_start(ii) = pos + 1
        if (pcap < 0) then
          call search_owner(i, dmax, nbr_list, pos)
        else
          nfresh = fresh_len(ii)
          if (in_ovf) then
            if (pos + nfresh > size(ovf%list)) call grow_int(ovf%list, pos, &
                 max(pos + nfresh, size(ovf%list) + size(ovf%list) / 4))
            ovf%list(pos + 1:pos + nfresh) = pool%list(fresh_at(ii) + 1:fresh_at(ii) + nfresh)
          else
            nbr_list(pos + 1:pos + nfresh) = pool%list(fresh_at(ii) + 1:fresh_at(ii) + nfresh)
          end if
          pos = pos + nfresh
        end if
        nbr_end(ii) = pos
        nn(i) = pos - nbr_start(ii) + 1
        if (hook) then
          if (pos - base > size(r2b)) call grow_real(r2b, nbr_start(ii) - 1 - base, &
               pos - base + size(r2b) / 4)
          do jj = nbr_start(ii), pos
            if (in_ovf) then
              j = ovf%list(jj)
            else
              j = nbr_list(jj)
            end if
            dx = x(i) - x(j); dy = y(i) - y(j); dz = z(i) - z(j)
            r2b(jj - base) = dx*dx + dy*dy + dz*dz
          end do
        end if
      else
        need = pos + rowlen
        if (in_ovf) then
          if (need > size(ovf%list)) call grow_int(ovf%list, pos, &
               max(need, size(ovf%list) + size(ovf%list) / 4))
        else if (pcap < 0 .and. need > size(nbr_list)) then
          call grow_int(nbr_list, pos, max(need, size(nbr_list) + size(nbr_list) / 8))
        end if
        if (need - base > size(r2b)) call grow_real(r2b, pos - base, need - base + size(r2b) / 4)
        xi = x(i); yi = y(i); zi = z(i)
        h2 = 4.0_dp * hp(i) * hp(i)
        nbr_start(ii) = pos + 1
        if (in_ovf) then
          call filter_run(sup_list, sup_start(ii), sup_end(ii), x, y, z, xi, yi, zi, h2, &
               ovf%list, r2b(pos - base + 1:), pos)
        else
          call filter_run(sup_list, sup_start(ii), sup_end(ii), x, y, z, xi, yi, zi, h2, &
               nbr_list, r2b(pos - base + 1:), pos)
        end if
        nbr_end(ii) = pos
        nn(i) = pos - nbr_start(ii) + 1
      end if
      if (hook .and. (ii - ii0 + 1 == filter_block .or. i == i2)) then
        if (in_ovf) then
          call on_block(ii0, ii, base, ovf%list, r2b, t)
        else
          call on_block(ii0, ii, base, nbr_list, r2b, t)
        end if
        ii0 = ii + 1
        base = pos
      end if
    end do
    if (in_ovf) ovf%n = pos
  end subroutine filter_chunk

  !> The rows that did not fit their thread's region (build_cells, filter_chunk), appended to
  !> list after position last; the starts and ends of their owner slots move with them.
  subroutine append_overflow(ovf, last, list, starts, ends)
    type(overflow_list), intent(in) :: ovf(0:)
    integer, intent(in) :: last
    integer, allocatable, intent(inout) :: list(:)
    integer, intent(inout) :: starts(:), ends(:)
    integer :: t, pos, k, ii
    integer(i8) :: need
    need = last
    do t = 0, ubound(ovf, 1)
      need = need + ovf(t)%n
    end do
    if (need == last) return
    if (need > size(list, kind=i8)) call grow_int(list, last, int(need))
    pos = last
    do t = 0, ubound(ovf, 1)
      if (ovf(t)%ns == 0) cycle
      list(pos + 1:pos + ovf(t)%n) = ovf(t)%list(1:ovf(t)%n)
      do k = 1, ovf(t)%ns
        ii = ovf(t)%slots(k)
        starts(ii) = starts(ii) + pos
        ends(ii) = ends(ii) + pos
      end do
      pos = pos + ovf(t)%n
    end do
  end subroutine append_overflow

  !> Append to list_out(pos+1:) the entries of list_in(k1:k2) closer than sqrt(h2) to
  !> (xi, yi, zi), in their order, and their squared distances to r2(1:); branch-free as
  !> owner_superset (list_out and r2 must have room for k2 - k1 + 1 more). The arrays are
  !> dummy arguments so that the loop runs in registers: a third faster than the same
  !> loop over the module's arrays.
  subroutine filter_run(list_in, k1, k2, px, py, pz, xi, yi, zi, h2, list_out, r2, pos)
    integer, intent(in) :: list_in(*), k1, k2
    real(dp), intent(in) :: px(*), py(*), pz(*), xi, yi, zi, h2
    integer, intent(inout) :: list_out(*), pos
    real(dp), intent(inout) :: r2(*)
    integer :: jj, j, p, k
    real(dp) :: dx, dy, dz, d2
    ! the squared distances first (vectorised arithmetic), then the branch-free
    ! compaction in place (slot p - pos + 1 <= k: nothing is overwritten before it is read)
    do jj = k1, k2
      j = list_in(jj)
      dx = xi - px(j); dy = yi - py(j); dz = zi - pz(j)
      r2(jj - k1 + 1) = dx*dx + dy*dy + dz*dz
    end do
    p = pos
    do jj = k1, k2
      k = jj - k1 + 1
      d2 = r2(k)
      list_out(p + 1) = list_in(jj)
      r2(p - pos + 1) = d2
      p = p + merge(1, 0, d2 < h2)
    end do
    pos = p
  end subroutine filter_run

  !> Enlarge buf to newcap entries, keeping the first nkeep.
  pure subroutine grow_real(buf, nkeep, newcap)
    real(dp), allocatable, intent(inout) :: buf(:)
    integer, intent(in) :: nkeep, newcap
    real(dp), allocatable :: tmp(:)
    allocate(tmp(newcap))
    tmp(1:nkeep) = buf(1:nkeep)
    call move_alloc(tmp, buf)
  end subroutine grow_real

  !> Sort each superset row by index, in linear time: transpose the rows (owner slots
  !> in increasing order into per-j columns, a counting sort by j), then transpose back
  !> (j in increasing order into the rows, which keep their places in sup_list). The
  !> owners go in blocks of about block_entries entries, so that the transposed block
  !> (held in nbr_list, which filter_lists overwrites next anyway) and its columns stay
  !> in cache; a block only visits the columns jlo..jhi its entries use (for particles
  !> stored in spatial order a narrow band). colstart is all zero between calls. The blocks
  !> are independent: with threads each takes blocks in turn, with columns and scratch of
  !> its own (N + block_entries integers per thread while it runs).
  subroutine sort_rows(nlocal)
    integer, intent(in) :: nlocal
    integer, parameter :: block_entries = 65536
    integer :: ii, ii1, tot, rowlen, need, nblocks, ib
    integer, allocatable :: bfirst(:)
    need = block_entries
    do ii = 1, nlocal
      need = max(need, sup_end(ii) - sup_start(ii) + 1)
    end do
    ! the blocks: rows up to `need` entries (at least one row)
    allocate(bfirst(nlocal + 2))
    nblocks = 0
    ii1 = 0
    do while (ii1 < nlocal)
      nblocks = nblocks + 1
      bfirst(nblocks) = ii1 + 1
      tot = 0
      do while (ii1 < nlocal)
        rowlen = sup_end(ii1 + 1) - sup_start(ii1 + 1) + 1
        if (tot + rowlen > need .and. ii1 >= bfirst(nblocks)) exit
        tot = tot + rowlen
        ii1 = ii1 + 1
      end do
    end do
    bfirst(nblocks + 1) = nlocal + 1
    if (nthreads == 1) then
      ! the transposed block in nbr_list (which filter_lists overwrites next anyway)
      if (allocated(nbr_list)) then
        if (size(nbr_list) < need) deallocate(nbr_list)
      end if
      if (.not. allocated(nbr_list)) allocate(nbr_list(need))
      if (allocated(colstart)) then
        if (size(colstart) /= npart) deallocate(colstart)
      end if
      if (.not. allocated(colstart)) then
        allocate(colstart(npart))
        colstart = 0
      end if
      do ib = 1, nblocks
        call sort_block(bfirst(ib), bfirst(ib + 1) - 1, colstart, nbr_list)
      end do
    else
      ! the blocks are independent: each thread with its own columns (kept between calls,
      ! all zero like colstart) and scratch
      if (allocated(thread_cols)) then
        if (size(thread_cols) /= nthreads) deallocate(thread_cols)
      end if
      if (.not. allocated(thread_cols)) allocate(thread_cols(0:nthreads - 1))
      do ib = 0, nthreads - 1
        if (allocated(thread_cols(ib)%a)) then
          if (size(thread_cols(ib)%a) /= npart) deallocate(thread_cols(ib)%a)
        end if
        if (.not. allocated(thread_cols(ib)%a)) then
          allocate(thread_cols(ib)%a(npart))
          thread_cols(ib)%a = 0
        end if
      end do
      !$omp parallel
      call sort_blocks_of_thread()
      !$omp end parallel
    end if
  contains
    subroutine sort_blocks_of_thread()
      integer, allocatable :: scratch(:)
      integer :: kb, me
      me = thread_id()
      allocate(scratch(need))
      !$omp do schedule(dynamic, 1)
      do kb = 1, nblocks
        call sort_block(bfirst(kb), bfirst(kb + 1) - 1, thread_cols(me)%a, scratch)
      end do
      !$omp end do
    end subroutine sort_blocks_of_thread
  end subroutine sort_rows

  !> One block ii0..ii1 of sort_rows: colstart (all zero on entry and on exit) has a slot per
  !> particle, tr room for the block's entries.
  subroutine sort_block(ii0, ii1, colstart, tr)
    integer, intent(in) :: ii0, ii1
    integer, intent(inout) :: colstart(:), tr(:)
    integer :: ii, jj, j, c, nxt, jlo, jhi
    ! colstart(j) = entries in column j, then the running sum: where column j starts
    jlo = npart + 1
    jhi = 0
    do ii = ii0, ii1
      do jj = sup_start(ii), sup_end(ii)
        j = sup_list(jj)
        colstart(j) = colstart(j) + 1
        jlo = min(jlo, j)
        jhi = max(jhi, j)
      end do
    end do
    c = 1
    do j = jlo, jhi
      nxt = c + colstart(j)
      colstart(j) = c
      c = nxt
    end do
    ! scatter: afterwards colstart(j) points past column j (= the start of column j + 1)
    do ii = ii0, ii1
      do jj = sup_start(ii), sup_end(ii)
        j = sup_list(jj)
        tr(colstart(j)) = ii
        colstart(j) = colstart(j) + 1
      end do
    end do
    ! gather: column j is tr(c : colstart(j) - 1), c = the end of column j - 1
    sup_end(ii0:ii1) = sup_start(ii0:ii1) - 1
    c = 1
    do j = jlo, jhi
      do jj = c, colstart(j) - 1
        ii = tr(jj)
        sup_end(ii) = sup_end(ii) + 1
        sup_list(sup_end(ii)) = j
      end do
      c = colstart(j)
      colstart(j) = 0
    end do
  end subroutine sort_block

  !> Size nbr_list, before filter_lists rewrites it, for about the last NN (the true part
  !> of the new supersets) plus the longest superset row (stores run ahead of the count);
  !> filter_lists grows it by 1/8 where that is short. No copy: nothing in it is kept.
  subroutine size_lists(nlocal, nn_prev)
    integer, intent(in) :: nlocal
    integer(i8), intent(in) :: nn_prev
    integer(i8) :: want
    integer :: ii, longest, total
    longest = 0
    total = 0
    do ii = 1, nlocal
      longest = max(longest, sup_end(ii) - sup_start(ii) + 1)
      total = total + sup_end(ii) - sup_start(ii) + 1
    end do
    ! without an earlier NN, the superset over (1 + skin)^3
    want = nn_prev
    if (want == 0) want = int(total / (1 + skin)**3, i8)
    want = int(1.05_dp * want, i8) + longest + 1024
    if (allocated(nbr_list)) then
      if (size(nbr_list, kind=i8) < want .or. 10 * size(nbr_list, kind=i8) > 13 * want) &
           deallocate(nbr_list)
    end if
    if (.not. allocated(nbr_list)) allocate(nbr_list(want))
  end subroutine size_lists

  !> STARCRASH_REGION_SCALE (a test setting, see region_scale), else 1.
  real(dp) function scale_from_environment() result(scale)
    character(len=32) :: text
    integer :: length, status, ios
    scale = 1
    call get_environment_variable('STARCRASH_REGION_SCALE', text, length, status)
    if (status /= 0 .or. length == 0) return
    read(text, *, iostat=ios) scale
    if (ios /= 0 .or. .not. scale > 0) scale = 1
  end function scale_from_environment

  !> The owner chunks and scatter windows of module threads for the current lists (each
  !> sorted by index, so its last entry is its farthest); where those windows would leave the
  !> later chunks most of their sums to record, the windows of contested particles.
  subroutine list_scatter_windows()
    integer :: ii, nlocal
    logical :: useful
    nlocal = max(0, n_upper - n_lower + 1)
    call thread_chunks(n_lower, n_upper)
    call sized_reach(nlocal)
    do ii = 1, nlocal
      reach(ii) = nbr_list(nbr_end(ii))
    end do
    call scatter_windows(n_lower, npart, reach(1:nlocal), useful)
    pair_loops = pair_loops + 1
    if (.not. useful) then
      call contested_windows(n_lower, npart, nbr_start, nbr_end, nbr_list, nn)
      if (records(0)%check_contested) contested_loops = contested_loops + 1
    end if
  end subroutine list_scatter_windows

  !> reach (kept between calls: a fresh array of N integers per call costs page faults) with
  !> room for nlocal owner slots.
  subroutine sized_reach(nlocal)
    integer, intent(in) :: nlocal
    if (allocated(reach)) then
      if (size(reach) >= nlocal) return
      deallocate(reach)
    end if
    allocate(reach(max(1, nlocal)))
  end subroutine sized_reach

  !> Room in thread t's record buffer (module threads) for what owner slots ii0..ii1 can
  !> record with nv values each: an owner whose list (in list, sorted) starts inside the window
  !> records nothing (it is itself in its list), any other at most its list and two records of
  !> its own.
  subroutine reserve_records(t, nv, ii0, ii1, list)
    integer, intent(in) :: t, nv, ii0, ii1, list(:)
    integer :: ii, more
    ! contested windows: each owner's room is made before it (reserve_owner_records)
    if (records(t)%check_contested) then
      call ensure_records(records(t), nv, 0)
      return
    end if
    if (t == 0) return
    more = 0
    do ii = ii0, ii1
      if (list(nbr_start(ii)) < wlo(t)) more = more + (nbr_end(ii) - nbr_start(ii) + 3)
    end do
    call ensure_records(records(t), nv, more)
  end subroutine reserve_records

  !> With contested windows (module threads), room in thread t's records for all that owner
  !> slot ii can record: its list and two records of its own.
  subroutine reserve_owner_records(t, ii)
    integer, intent(in) :: t, ii
    if (records(t)%check_contested) call ensure_records(records(t), records(t)%nv, &
         nbr_end(ii) - nbr_start(ii) + 3)
  end subroutine reserve_owner_records

  !> The longest list of this rank's owners (at least 1): the size of per-list buffers.
  integer function longest_list()
    longest_list = 1
    if (.not. allocated(nbr_start)) return
    if (size(nbr_start) > 0) longest_list = max(1, maxval(nbr_end - nbr_start + 1))
  end function longest_list

  !> Entries used and allocated: the filtered lists and the supersets of this rank.
  subroutine list_sizes(nbr_used, nbr_cap, sup_used, sup_cap)
    integer, intent(out) :: nbr_used, nbr_cap, sup_used, sup_cap
    nbr_used = 0; nbr_cap = 0; sup_used = 0; sup_cap = 0
    if (allocated(nbr_list)) nbr_cap = size(nbr_list)
    if (allocated(sup_list)) sup_cap = size(sup_list)
    if (allocated(nbr_start)) then
      nbr_used = sum(nbr_end - nbr_start + 1)
      sup_used = sum(sup_end - sup_start + 1)
    end if
  end subroutine list_sizes

  !> NNMIN, NNMAX, AVG, SIG over particles with a list (spec §3.1 item 7; int64 sums, B21).
  subroutine neighbour_stats(nnmin, nnmx, avg, sig)
    integer, intent(out) :: nnmin, nnmx, avg, sig
    integer(i8) :: s1, s2
    integer :: i
    s1 = 0; s2 = 0
    nnmin = huge(1); nnmx = 0
    do i = 1, npart
      s1 = s1 + nn(i)
      s2 = s2 + int(nn(i), i8) * int(nn(i), i8)
      nnmin = min(nnmin, nn(i)); nnmx = max(nnmx, nn(i))
    end do
    avg = int(s1 / npart)
    sig = int(sqrt(max(0.0_dp, real(s2, dp) / npart - real(avg, dp)**2)))
  end subroutine neighbour_stats

  subroutine print_stats()
    integer :: nnmin, nnmx, avg, sig
    call neighbour_stats(nnmin, nnmx, avg, sig)
    write(*, '(a,i12,a,i12)') ' NNMIN:', nnmin, '  NNMAX:', nnmx
    write(*, '(a,i12,a,i12)') '  AVG:', avg, '  SIG:', sig
  end subroutine print_stats

  !> ADJUST: move every h towards NNOPT neighbours, then clamp (spec §3.2).
  subroutine adjust()
    integer :: i, k, nlow, nhigh, kmax
    real(dp), parameter :: third = 1.0_dp / 3.0_dp
    real(dp), allocatable :: factor(:)
    ! NN takes few distinct values: 1 + (NNOPT/NN)^(1/3) from a table of them, one pow per
    ! value instead of per particle (which was 2% of an iteration; round-off only: the
    ! per-particle loop had been vectorised with the vector libm's pow)
    kmax = max(1, maxval(nn(1:npart)))
    allocate(factor(kmax))
    do k = 1, kmax
      factor(k) = 1.0_dp + (real(nnopt, dp) / real(k, dp))**third
    end do
    do i = 1, npart
      if (nn(i) > 0) hp(i) = hp(i) * 0.5_dp * factor(nn(i))
    end do
    if (hmin > 0) then
      nlow = count(hp(1:npart) < hmin)
      where (hp(1:npart) < hmin) hp(1:npart) = hmin
      if (nlow > 0 .and. is_root() .and. .not. quiet) &
           write(*, '(a,i10,a)') ' ADJUST:', nlow, ' particles had h < HMIN'
    end if
    if (hmax > 0) then
      nhigh = count(hp(1:npart) > hmax)
      where (hp(1:npart) > hmax) hp(1:npart) = hmax
      if (nhigh > 0 .and. is_root() .and. .not. quiet) &
           write(*, '(a,i10,a)') ' ADJUST:', nhigh, ' particles had h > HMAX'
    end if
  end subroutine adjust

end module neighbours
