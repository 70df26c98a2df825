!> threads: OpenMP threads inside a rank (hybrid MPI + OpenMP), with results that do not depend
!> on the thread count by one bit.
!>
!> The owner loops of a rank (its n_lower..n_upper, module parallel) are split into nthreads
!> contiguous chunks, one per thread (thread_chunks). The gather-scatter pair loops (RHOS,
!> VDOTS, ADOTS) add to a neighbour j as well as to the owner i, and a sum in floating point
!> depends on its order: sequentially, j receives the contributions of the owners in
!> increasing i. To keep exactly that order with any number of threads, each thread t adds
!> directly only inside its window wlo(t)..whi(t) (scatter_windows), where
!>   wlo(0) = 1,  wlo(t) = 1 + max { j in L(i) : i before chunk t },  whi(t) = wlo(t+1) - 1,
!> and the last window ends at N. No earlier chunk reaches a window, windows are disjoint, and
!> every other contribution (to j below wlo(t): the chunk's first rows and what it adds to
!> earlier particles) goes in order into the thread's record buffer (scatter_buffer), which
!> replay_records adds afterwards, chunk by chunk in thread order. For every j that is the
!> sequential order of its additions, so 1, 2, ... threads give the same bits as the serial
!> loop (which is the one-thread case: one window 1..N, no record). The replayed share is
!> small where particles are stored in spatial order (a few planes of a lattice per chunk).
!> Where an earlier chunk reaches far (two stars in contact, numbered star by star: the contact
!> layer of the first star has neighbours all through the second's numbers), such windows would
!> leave the later chunks nearly everything to record, and contested_windows is used instead:
!> each chunk's window is its own range of owners, and a particle j that an earlier chunk has in
!> a list is contested: its window's chunk records its additions to j as well, so that all of
!> j's additions are replayed, thread by thread, in owner order (the chunks reaching beyond their
!> window record those additions anyway). Again the serial order for every j, with any threads.
!> Without OpenMP (a build with -Dopenmp=disabled) nthreads = 1.
!> Run-time parameters: OMP_NUM_THREADS (the environment; unset: 1 thread; more than the cores
!> this process may run on is a warning, not a failure).
module threads
  !$ use omp_lib, only: omp_get_max_threads, omp_get_num_procs, omp_get_thread_num, &
  !$      omp_set_num_threads
  use kinds, only: dp, i8
  implicit none
  private

  integer, public :: nthreads = 1
  !> owner chunks tlo(t)..thi(t), t = 0..nthreads-1 (set by thread_chunks)
  integer, allocatable, public :: tlo(:), thi(:)
  !> scatter windows (scatter_windows)
  integer, allocatable, public :: wlo(:), whi(:)

  !> One thread's records: rec_j(k) gets rec_v(1:nv, k) added (at rec_j, rec_j + n, ...).
  type, public :: scatter_buffer
    integer :: nrec = 0
    integer :: nv = 0               !< values per record of the current loop (<= size(rec_v, 1))
    !> the windows are contested_windows': an addition to a contested particle is recorded, and
    !> the loop makes room for each owner's records before it (ensure_records)
    logical :: check_contested = .false.
    integer, allocatable :: rec_j(:)
    real(dp), allocatable :: rec_v(:, :)
  end type scatter_buffer
  type(scatter_buffer), allocatable, public :: records(:)
  !> contested(j) (contested_windows): an earlier chunk than j's window's adds to particle j
  logical(1), allocatable, public :: contested(:)
  !> the pair loops over the neighbour lists of this rank, and those that had contested windows
  integer, public :: pair_loops = 0, contested_loops = 0
  !> contested windows are taken where the additions to contested particles (all recorded, 28-36
  !> bytes each) are at most this fraction of all pairs: the reference collision hy1_ngr2 reaches
  !> 0.23 at t = 6, Monte Carlo particles in random memory order 0.5 and more
  real(dp), parameter :: contested_fraction = 1.0_dp / 3.0_dp

  public :: threads_init, thread_chunks, scatter_windows, contested_windows, ensure_records, &
       replay_records, adds_directly
  public :: threads_warning, first_in_window, thread_id

contains

  !> The thread count of this process: OMP_NUM_THREADS, and 1 where it is not set (so that
  !> a plain MPI run keeps one thread per rank instead of one per core on every rank).
  subroutine threads_init()
    integer :: length, status
    nthreads = 1
    call get_environment_variable('OMP_NUM_THREADS', length=length, status=status)
    !$ if (status == 0 .and. length > 0) then
    !$   nthreads = max(1, omp_get_max_threads())
    !$ else
    !$   call omp_set_num_threads(1)
    !$ end if
    if (allocated(records)) then
      if (size(records) /= nthreads) deallocate(records)
    end if
    if (.not. allocated(records)) allocate(records(0:nthreads - 1))
  end subroutine threads_init

  !> The number of the calling thread, 0..nthreads-1 (0 outside a parallel region).
  integer function thread_id()
    thread_id = 0
    !$ thread_id = omp_get_thread_num()
  end function thread_id

  !> A warning line when more threads than cores are asked for ('' otherwise).
  function threads_warning() result(msg)
    character(len=:), allocatable :: msg
    integer :: ncores
    character(len=240) :: buf
    msg = ''
    ncores = nthreads
    !$ ncores = omp_get_num_procs()
    if (nthreads > ncores) then
      write(buf, '(a,i0,a,i0,a,a)') 'warning: OMP_NUM_THREADS=', nthreads, ' is more than the ', &
           ncores, trim(merge(' core ', ' cores', ncores == 1)), ' this process may use; the threads '// &
           'will share them (mpirun binds '// &
           'each rank to one core unless told --bind-to none or --map-by slot:PE=<threads>)'
      msg = trim(buf)
    end if
  end function threads_warning

  !> Contiguous chunks of lo..hi, one per thread (a thread may get none).
  subroutine thread_chunks(lo, hi)
    integer, intent(in) :: lo, hi
    integer :: t, n, stride
    if (allocated(tlo)) then
      if (size(tlo) /= nthreads) deallocate(tlo, thi, wlo, whi)
    end if
    if (.not. allocated(tlo)) allocate(tlo(0:nthreads-1), thi(0:nthreads-1), &
         wlo(0:nthreads-1), whi(0:nthreads-1))
    n = max(0, hi - lo + 1)
    stride = (n + nthreads - 1) / nthreads
    do t = 0, nthreads - 1
      tlo(t) = lo + t * stride
      thi(t) = min(tlo(t) + stride - 1, hi)
    end do
  end subroutine thread_chunks

  !> The windows of the chunks for lists sorted by index: reach(ii) is the largest index
  !> in owner slot ii's list (0 for an empty list), slot ii = i - lo + 1; n = N. useful:
  !> .false. when the chunks after the first would start more than half of their owners below
  !> their windows (particles in random memory order: nearly everything they add would be
  !> recorded and replayed, slower than one thread); collapse: then one chunk does it all.
  subroutine scatter_windows(lo, n, reach, useful, collapse)
    integer, intent(in) :: lo, n, reach(:)
    logical, intent(out), optional :: useful
    logical, intent(in), optional :: collapse
    integer :: t, far, ii, below, owners
    records(:)%check_contested = .false.
    far = 0
    wlo(0) = 1
    do t = 1, nthreads - 1
      ! the farthest index of any owner before chunk t
      do ii = tlo(t - 1) - lo + 1, min(thi(t - 1), tlo(t) - 1) - lo + 1
        far = max(far, reach(ii))
      end do
      wlo(t) = max(far + 1, wlo(t - 1))
    end do
    do t = 0, nthreads - 2
      whi(t) = wlo(t + 1) - 1
    end do
    whi(nthreads - 1) = n
    below = 0
    owners = 0
    do t = 1, nthreads - 1
      owners = owners + max(0, thi(t) - tlo(t) + 1)
      below = below + max(0, min(wlo(t), thi(t) + 1) - tlo(t))
    end do
    if (present(useful)) useful = (2 * below <= owners)
    if (present(collapse)) then
      if (collapse .and. 2 * below > owners) call one_chunk(n)
    end if
  end subroutine scatter_windows

  !> All owners in the first chunk, the others empty: the serial order, no replay.
  subroutine one_chunk(n)
    integer, intent(in) :: n
    records(:)%check_contested = .false.
    thi(0) = thi(nthreads - 1)
    tlo(1:) = thi(0) + 1
    thi(1:) = thi(0)
    wlo(0) = 1
    whi(0) = n
    wlo(1:) = n + 1
    whi(1:) = n
  end subroutine one_chunk

  !> The windows of the chunks when scatter_windows' would not be useful (module header): chunk
  !> t's window is its own owners, wlo(t) = tlo(t) (the first from 1, the last to n), and every
  !> particle j beyond the window of a chunk that has j in a list of its owners (lists sorted by
  !> index: owner slot ii = i - lo + 1 holds list(starts(ii):ends(ii))) is contested. All
  !> additions to a contested j are recorded, about nn(j) of them (the length of its own list):
  !> where that is more than contested_fraction of all pairs (particles in random memory order:
  !> half of them contested), the threads would replay most of the sums, with records of up to
  !> 9 times the lists' memory, and all owners go in one chunk instead (one_chunk).
  subroutine contested_windows(lo, n, starts, ends, list, nn)
    integer, intent(in) :: lo, n, starts(:), ends(:), list(:), nn(:)
    integer :: t, i, k
    integer(i8) :: expected, pairs
    if (allocated(contested)) then
      if (size(contested) < n) deallocate(contested)
    end if
    if (.not. allocated(contested)) allocate(contested(n))
    contested(1:n) = .false.
    wlo(0) = 1
    do t = 1, nthreads - 1
      wlo(t) = min(max(tlo(t), wlo(t - 1)), n + 1)
    end do
    do t = 0, nthreads - 2
      whi(t) = wlo(t + 1) - 1
    end do
    whi(nthreads - 1) = n
    do t = 0, nthreads - 2
      do i = tlo(t), thi(t)
        do k = ends(i - lo + 1), starts(i - lo + 1), -1
          if (list(k) <= whi(t)) exit
          contested(list(k)) = .true.
        end do
      end do
    end do
    expected = 0
    pairs = 0
    do i = 1, n
      pairs = pairs + nn(i)
      if (contested(i)) expected = expected + nn(i)
    end do
    if (real(expected, dp) > contested_fraction * real(pairs, dp)) then
      call one_chunk(n)
      return
    end if
    records(:)%check_contested = .true.
  end subroutine contested_windows

  !> Whether an addition to particle j goes directly into the sums (inside the window wl..wh
  !> and not contested) rather than into the records rec.
  pure logical function adds_directly(j, wl, wh, rec)
    integer, intent(in) :: j, wl, wh
    type(scatter_buffer), intent(in) :: rec
    adds_directly = (j >= wl .and. j <= wh)
    ! (contested is allocated only where some buffer checks it)
    if (adds_directly .and. rec%check_contested) adds_directly = .not. contested(j)
  end function adds_directly

  !> The first position k of the increasing list with list(k) >= wl (size(list) + 1 if none):
  !> a list below the window of its thread is recorded up to k - 1 (module header).
  pure integer function first_in_window(list, wl) result(k)
    integer, intent(in) :: list(:), wl
    integer :: lo, hi, mid
    k = 1
    if (size(list) == 0) return
    if (list(1) >= wl) return
    lo = 1
    hi = size(list) + 1
    ! invariant: list(lo) < wl, and hi = size + 1 or list(hi) >= wl
    do while (hi - lo > 1)
      mid = (lo + hi) / 2
      if (list(mid) >= wl) then
        hi = mid
      else
        lo = mid
      end if
    end do
    k = hi
  end function first_in_window

  !> Room in buffer b for `more` records of nv values beyond its nrec. An empty buffer keeps
  !> its memory when nv changes (the density loops record 1 value, the force loops 3 or 4, and
  !> they alternate every step): only rows 1..nv of rec_v are used, so a buffer is reallocated
  !> only when it is too short or has fewer rows than nv.
  subroutine ensure_records(b, nv, more)
    type(scatter_buffer), intent(inout) :: b
    integer, intent(in) :: nv, more
    integer, allocatable :: jtmp(:)
    real(dp), allocatable :: vtmp(:, :)
    integer :: cap, rows
    if (allocated(b%rec_j)) then
      if (b%nrec == 0 .and. size(b%rec_v, 1) < nv) deallocate(b%rec_j, b%rec_v)
    end if
    b%nv = nv
    if (.not. allocated(b%rec_j)) then
      allocate(b%rec_j(max(more, 4096)), b%rec_v(nv, max(more, 4096)))
      return
    end if
    if (b%nrec + more <= size(b%rec_j)) return
    cap = max(b%nrec + more, size(b%rec_j) + size(b%rec_j) / 2)
    rows = size(b%rec_v, 1)
    allocate(jtmp(cap), vtmp(rows, cap))
    jtmp(1:b%nrec) = b%rec_j(1:b%nrec)
    vtmp(1:nv, 1:b%nrec) = b%rec_v(1:nv, 1:b%nrec)
    call move_alloc(jtmp, b%rec_j)
    call move_alloc(vtmp, b%rec_v)
  end subroutine ensure_records

  !> Add every thread's records to arr, thread by thread in order: value v of record k goes
  !> to arr(rec_j(k) + (v - 1) * stride), or with `last` its last value to last(rec_j(k)).
  !> The buffers are emptied.
  subroutine replay_records(arr, stride, last)
    real(dp), intent(inout) :: arr(*)
    integer, intent(in) :: stride
    real(dp), intent(inout), optional :: last(:)
    integer :: t, k, v, j, nv
    do t = 0, nthreads - 1
      if (records(t)%nrec == 0) cycle
      nv = records(t)%nv
      if (present(last)) nv = nv - 1
      do k = 1, records(t)%nrec
        j = records(t)%rec_j(k)
        do v = 1, nv
          arr(j + (v - 1) * stride) = arr(j + (v - 1) * stride) + records(t)%rec_v(v, k)
        end do
        if (present(last)) last(j) = last(j) + records(t)%rec_v(nv + 1, k)
      end do
      records(t)%nrec = 0
    end do
  end subroutine replay_records

end module threads
