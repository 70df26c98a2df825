!> gravity_fft: QGRAV, FFT self-gravity of the particles on a zero-padded mesh.
!>
!> Computes the potential GRPOT and the acceleration (GX, GY, GZ) of N point masses (G = 1):
!>   spec §6.1  box selection by NGR (1 fixed, 2 extent, 21 extent then fixed after TGR,
!>              90-99 / 290-299 / 398 mass-fraction cuts once a particle leaves the LIM box);
!>   spec §6.2  grid geometry: NGRAV mass nodes per dimension, HX = (XGRMAX-XGRMIN)/(NGRAV-2.2),
!>              XMIN = XGRMIN - 1.1 HX, FFT grid NNGRAV = 2 NGRAV (zero padding, no aliasing);
!>   spec §6.3  Green's function G = -1/(4 pi r), d = min(k-1, NNGRAV+1-k) in all three
!>              dimensions (fix of B3: independent of the decomposition), G(0) = -1/(pi r_c);
!>   spec §6.4  cloud-in-cell masses, Phi = IFFT[FFT(4 pi M) FFT(G)] / NNGRAV^3, product over
!>              exactly the r2c half spectrum (fix of B1);
!>   spec §6.5  central-difference mesh forces, zero on the first node of every dimension
!>              (x, y as the original; z = 0 on plane 1 is the fix of B2), CIC interpolation;
!>   spec §6.6  monopole of the inside mass for particles off the mesh, with the reaction;
!>   optional   subtraction of each particle's interaction with its own CIC cloud (selfcorr).
!> QGRAV2 (spec §7.1): QGRAV plus the tidal tensor g_ab = -d2 Phi/dx_a dx_b from second
!>   differences of the same mesh potential (and its point-mass form off the mesh).
!> QGRAVRAD (spec §7.3): the BDS radiation-reaction potential, lap R = 4 pi (Q3_ab x_b) d_a rho,
!>   solved with the same plans and Green's spectrum; returns -grad R at the particles.
!>   B11 fixed: the 4 pi lives in the Green's spectrum, so every source node is scaled.
!> QGRAV_LONG and QGRAV_BAND (NGRADH = 1, module gravity_short): the long-range part of the
!>   kernel-softened gravity on the same plans, and the band of its fine level; TSC masses, the
!>   window deconvolved, the potential and its exact gradient (the routines' comments).
!>   QGRAV_LONG shares QGRAV's spectrum buffer gred (green_split says whose spectrum it holds),
!>   QGRAV_BAND has its own (gband); NGRADH = 0 runs compute exactly as before.
!>
!> Parallel layout (replicated particles, spec §11 B3). Only the planes z = 1..NGRAV+1 of
!> the real mesh are ever non-zero or read (below), and only those are stored: they are split
!> into z-slabs of ceil((NGRAV+1)/P) planes over the P ranks. Every rank loops over ALL
!> particles in the same order and deposits only into the z-planes it owns, so each mesh value
!> is the same floating-point sum as on one rank. After the convolution the potential planes
!> (all that the interpolation reads) are gathered onto every rank with one MPI_Allgatherv;
!> each rank interpolates its share of the particles (interpolate_shared: ceil(N/P) in index
!> order, independent of the hydro's owner ranges) and the shares of GX, GY, GZ, GRPOT are
!> gathered (MPI_Allgatherv, no reduction): the outputs are identical on all ranks and the
!> same bits for any P. (Each rank interpolating every particle cost a third of QGRAV on 2
!> ranks at 10^5 particles.)
!>
!> FFT, pruned (spec §6.4 allows any transform pair equivalent to the 3-D r2c/c2r). With
!> m = NGRAV+1: the CIC masses live on nodes 1..NGRAV (I <= NGRAV-1, plus I+1), the QGRAVRAD
!> source on 1..m, and phi, its differences (QGRAV2) and R (QGRAVRAD) are read on 1..m only.
!> So the input is zero outside the cube 1..m of the padded NNGRAV^3 mesh and only that cube
!> of the output is needed. Dimension by dimension (x fastest, z distributed):
!>   forward : r2c along x for the m x m rows y, z <= m (a zero row transforms to zero);
!>             c2c along y for all kx on the m planes z <= m; c2c along z for every (kx, ky);
!>   product : with the real Green's spectrum;
!>   backward: c2c along z for every (kx, ky), keeping z <= m; c2c along y on those m planes;
!>             c2r along x for the rows y <= m of them.
!> That is ~59 % of the line transforms of the full 3-D pair. The x and y stages run plane by
!> plane (a plane, m x NNGRAV complex, stays in cache), the z stage one ky at a time through a
!> scratch column block zbuf(m, NNGRAV) that is zero-padded in z, multiplied and transformed
!> back in cache. Serial FFTW plans (advanced interface, FFTW_ESTIMATE: deterministic), made
!> once in qgrav_setup. On P > 1 ranks one MPI_Alltoallw moves the y-transformed planes
!> (z-slabs) into ky-slabs slab(kx, ky, z) of ceil(NNGRAV/P) rows holding all z <= m, and one
!> moves them back after the z stage; MPI datatypes (a strided vector per peer on the plane
!> side, a contiguous block on the slab side) do the packing, and the zeros of z > m are never
!> sent. The slab has the layout the planes have on one rank, where it is the mesh buffer
!> itself and nothing moves. Every line transform is the same plan on the same data on
!> any number of ranks, so the results do not depend on P (measured: bitwise identical).
!>
!> Green's spectrum (§6.3): G is even in every dimension (G(j) = G(NNGRAV-j)), so its DFT is
!> real and even and equals the 3-D DCT-I (FFTW_REDFT00, size m: the NNGRAV/2+1 = m distinct
!> values per dimension, which are exactly the nodes 1..m) of G on the octant 1..m. It is
!> computed that way (dct1_3d: r2c lines of the even extension), replicated on every rank
!> (m^3 values, 2.2 MB at NGRAV = 64), and the
!> product reads it through the mirror k -> NNGRAV+2-k in ky and kz. The full padded mesh of G
!> is never built.
!> Memory (NGRAV = 64, one rank): the mesh buffer m x NNGRAV x m complex 8.7 MB (real mesh and
!> spectrum share it), the Green's octant 2.2 MB, phi 2.2 MB; on P ranks the mesh buffer and the
!> slab are each ~8.7/P MB (before: a 17 MB 3-D FFTW-MPI buffer and 8.5 MB of Green's
!> spectrum on one rank).
!> Planning: FFTW_ESTIMATE (see qgrav_setup): deterministic plans, hence the same bits from
!> run to run and rank to rank, and no planning pause.
!>
!> Run-time parameters: NGRAV (qgrav_setup), NGR, XGRMIN..ZGRLIM (the box), T, selfcorr
!> (params%gravself), verbose.  Constants: NAMX = 2000, TGR = 5 (spec Appendix A).
module gravity_fft
  use, intrinsic :: iso_c_binding
  use, intrinsic :: iso_fortran_env, only: output_unit
  use mpi, only: MPI_COMM_NULL, MPI_INTEGER, MPI_DOUBLE_PRECISION, MPI_IN_PLACE, &
       MPI_DATATYPE_NULL, MPI_ADDRESS_KIND, MPI_Initialized, MPI_Comm_dup, MPI_Comm_free, &
       MPI_Comm_rank, MPI_Comm_size, MPI_Allgather, MPI_Allgatherv, MPI_Alltoallw, &
       MPI_Type_contiguous, MPI_Type_create_hvector, MPI_Type_create_hindexed, &
       MPI_Type_commit, MPI_Type_free, MPI_Allreduce, MPI_SUM
  use kinds, only: dp, pi, fourpi
  use parallel, only: abort_run
  use threads, only: nthreads, thread_id
  implicit none
  private
  include 'fftw3.f03'

  public :: qgrav_setup, qgrav, qgrav_release, qgrav_is_setup, qgrav2, qgravrad, qgrav_long, &
       qgrav_band, long_range_pair, split_shift, long_range_shifted

  integer, parameter :: namx = 2000          !< bins of the NGR = 9x mass histograms (spec §6.1)
  real(dp), parameter :: tgr = 5.0_dp        !< NGR = 21 switch time (spec §6.1)
  real(dp), parameter :: rtiny = 1.0e-10_dp  !< added to r in the Green's function (spec §6.3)

  logical :: ready = .false.           !< plans and buffers exist
  logical :: first_call = .true.       !< print 'INITIALIZING GT' at the first qgrav call
  logical :: green_ok = .false.        !< gred holds the spectrum for hcache
  !> gred holds the long-range spectrum of qgrav_long (split at rs_cache), not QGRAV's
  logical :: green_split = .false.
  real(dp) :: rs_cache = -1.0_dp, rc_cache = -1.0_dp
  logical :: told_off_mesh = .false.   !< qgrav_long said how it treats matter off the mesh
  !> the band spectrum of qgrav_band (the fine level), for band_key = (HX, HY, HZ, rs, rc, rs0, rc0)
  real(C_DOUBLE), allocatable, target :: gband(:, :, :)
  real(dp) :: band_key(7) = -1.0_dp
  integer :: user_comm = MPI_COMM_NULL !< the handle given to qgrav_setup
  integer :: gcomm = MPI_COMM_NULL     !< our duplicate of it
  integer :: grank = 0, gsize = 1
  integer :: ng = 0                    !< NGRAV
  integer :: nn = 0                    !< NNGRAV = 2 NGRAV
  integer :: m = 0                     !< NGRAV+1 = NNGRAV/2+1: stored planes, rows and kx
  integer(C_INTPTR_T) :: local_nz = 0, z0 = 0   !< owned real z-planes z0+1..z0+local_nz (<= m)
  integer(C_INTPTR_T) :: local_ny = 0, y0 = 0   !< owned spectral ky-rows y0+1..y0+local_ny
  !> Serial line plans (pruned transform, see the header): r2c / c2r along x of the m rows of
  !> one plane; c2c along the second index of an (m, nn) complex block, forward and backward
  !> (the y stage on a plane, the z stage on zbuf). plan_xf also makes the DCT-I lines of the
  !> Green's spectrum (green_spectrum).
  type(C_PTR) :: plan_xf = C_NULL_PTR, plan_xb = C_NULL_PTR
  type(C_PTR) :: plan_lf = C_NULL_PTR, plan_lb = C_NULL_PTR
  type(C_PTR) :: cbuf = C_NULL_PTR, tbuf = C_NULL_PTR, zbufp = C_NULL_PTR, gbuf = C_NULL_PTR
  !> The mesh: real rows rmesh(1:nn, y, z) (r2c in-place padding to 2m), the same memory as
  !> complex cmesh(kx, y, z); z-planes z0+1..z0+local_nz, all of them inside 1..m.
  real(C_DOUBLE), pointer, contiguous :: rmesh(:, :, :) => null()            !< (2m, nn, local_nz)
  complex(C_DOUBLE_COMPLEX), pointer, contiguous :: cmesh(:, :, :) => null() !< (m, nn, local_nz)
  !> The z stage's input: slab(kx, ky, z) for the owned ky and all z <= m. On one rank it is
  !> cmesh itself; on P > 1 its own buffer, filled by the all-to-all exchange.
  complex(C_DOUBLE_COMPLEX), pointer, contiguous :: slab(:, :, :) => null() !< (m, local_ny, m)
  !> The exchange (P > 1), one MPI_Alltoallw each way: ptype(p) is the part of cmesh that
  !> peer p owns in ky (all kx, its ky range, my planes: a strided vector), stype(p) the part
  !> of slab that comes from p (all kx, my ky, p's planes: contiguous); count 0 or 1.
  integer, allocatable :: ptype(:), stype(:), pcnt(:), scnt(:), zdsp(:)
  !> Scratch of the z stage: all kx and the nn kz of one ky (zero padded from z = m+1).
  complex(C_DOUBLE_COMPLEX), pointer, contiguous :: zbuf(:, :) => null()     !< (m, nn)
  !> one z buffer per thread (module threads; zbufs(0) is zbuf)
  type :: thread_zbuf
    type(C_PTR) :: p = C_NULL_PTR
    complex(C_DOUBLE_COMPLEX), pointer, contiguous :: c(:, :) => null()
    real(C_DOUBLE), pointer, contiguous :: r(:, :) => null()   !< the same as reals (2m, nn)
  end type thread_zbuf
  type(thread_zbuf), allocatable :: zbufs(:)
  !> the owned planes of thread t in the deposits: plane_first(t)..plane_first(t+1)-1
  integer, allocatable :: plane_first(:)
  real(C_DOUBLE), pointer, contiguous :: zreal(:, :) => null()  !< zbuf as reals (2m, nn)
  !> Green's spectrum times 4 pi / NNGRAV^3 on the octant kx, ky, kz <= m (real and even,
  !> header): ghat(kx, ky, kz) = gred(kx, kfold(ky), kfold(kz)).
  real(C_DOUBLE), pointer, contiguous :: gred(:, :, :) => null()             !< (m, m, m)
  integer, allocatable :: kfold(:)     !< k -> k for k <= m, NNGRAV+2-k above (the mirror)
  !> The owned ky rows in the order the z stage visits them: by increasing mirrored row
  !> kfold(ky), so that consecutive rows read neighbouring (or, for ky and its mirror, the
  !> same) rows of the Green's octant from cache. Any order gives the same bits.
  integer, allocatable :: zorder(:)
  !> Potential on nodes 1..NGRAV+1 in every dimension, the same on every rank.
  real(dp), allocatable :: phi(:, :, :)
  integer, allocatable :: gcounts(:), gdispls(:)   !< Allgatherv layout of phi (per rank)
  integer :: klo = 1, khi = 0          !< owned planes inside 1..NGRAV+1 (empty if klo > khi)
  real(dp) :: hcache(3) = -1.0_dp      !< (HX, HY, HZ) of the spectrum in gred
  !> 4 pi G at node offsets 0..2 in each dimension (= -1/r, origin -4/r_c): the self terms.
  real(dp) :: gnear(0:2, 0:2, 0:2) = 0.0_dp
  !> Radiation-reaction potential R on nodes 1..NGRAV+1 (QGRAVRAD), the same on every rank.
  real(dp), allocatable :: rrad(:, :, :)
  !> CIC masses of QGRAVRAD on nodes 0..NGRAV+2 (a zero frame for the source stencil),
  !> deposited on every rank from all particles in order (rank-independent bits).
  real(dp), allocatable :: rho1(:, :, :)

contains

  !> .true. when plans and buffers exist for this communicator handle and NGRAV.
  logical function qgrav_is_setup(fcomm, ngrav)
    integer, intent(in) :: fcomm, ngrav
    qgrav_is_setup = ready .and. fcomm == user_comm .and. ngrav == ng
  end function qgrav_is_setup

  !> Plans and buffers for NGRAV mass nodes per dimension (FFT grid 2 NGRAV) on the
  !> communicator handle `fcomm`. Collective. Calling it again re-plans (for a new NGRAV).
  !> Plans with FFTW_ESTIMATE: reproducible bits (measured: identical on 1, 2, 3, 4 and 6
  !> ranks). FFTW_MEASURE plans may differ from run to run and from rank to rank, changing
  !> the round-off of otherwise identical runs; for the former 3-D FFTW-MPI plans it cost
  !> 0.5 s (NGRAV = 64) to 3 s (128) for at most ~20 % (benchmarks/README.md row 17).
  subroutine qgrav_setup(fcomm, ngrav)
    integer, intent(in) :: fcomm
    integer, intent(in) :: ngrav
    integer(C_INTPTR_T) :: m8, nn8
    integer(C_INT) :: flags
    integer :: ierr, r, lo, hi, np1sq, k, bz, by, nord, fyrow, t
    integer, allocatable :: allz(:, :)
    logical :: mpi_up
    character(len=80) :: msg

    call MPI_Initialized(mpi_up, ierr)
    if (.not. mpi_up) call abort_run('QGRAV: qgrav_setup called before MPI_Init', 2)
    if (ngrav < 4) then
      write(msg, '(a,i0,a)') 'QGRAV: NGRAV=', ngrav, ' is too small (need NGRAV >= 4)'
      call abort_run(trim(msg), 2)
    end if
    if (real(ngrav + 1, dp)**3 > real(huge(1), dp)) then
      write(msg, '(a,i0,a)') 'QGRAV: NGRAV=', ngrav, ' is too large (gather counts overflow)'
      call abort_run(trim(msg), 2)
    end if
    if (ready) call qgrav_release()

    user_comm = fcomm
    call MPI_Comm_dup(fcomm, gcomm, ierr)
    call MPI_Comm_rank(gcomm, grank, ierr)
    call MPI_Comm_size(gcomm, gsize, ierr)
    ng = ngrav
    nn = 2 * ngrav
    m = ngrav + 1
    m8 = int(m, C_INTPTR_T)
    nn8 = int(nn, C_INTPTR_T)

    ! Our slabs (header): the m stored z-planes in blocks of bz = ceil(m/P), the nn spectral
    ! ky-rows in blocks of by = ceil(nn/P); the last ranks may hold fewer or none.
    bz = (m + gsize - 1) / gsize
    by = (nn + gsize - 1) / gsize
    z0 = int(min(grank * bz, m), C_INTPTR_T)
    local_nz = int(min(bz, m - int(z0)), C_INTPTR_T)
    y0 = int(min(grank * by, nn), C_INTPTR_T)
    local_ny = int(min(by, nn - int(y0)), C_INTPTR_T)
    cbuf = fftw_alloc_complex(m8 * nn8 * max(local_nz, 1_C_INTPTR_T))
    call c_f_pointer(cbuf, rmesh, [2 * m8, nn8, max(local_nz, 1_C_INTPTR_T)])
    call c_f_pointer(cbuf, cmesh, [m8, nn8, max(local_nz, 1_C_INTPTR_T)])
    if (gsize > 1) then
      tbuf = fftw_alloc_complex(m8 * max(local_ny, 1_C_INTPTR_T) * m8)
      call c_f_pointer(tbuf, slab, [m8, max(local_ny, 1_C_INTPTR_T), m8])
      call exchange_types(bz, by)
    else
      slab => cmesh
    end if
    zbufp = fftw_alloc_complex(m8 * nn8)
    call c_f_pointer(zbufp, zbuf, [m8, nn8])
    call c_f_pointer(zbufp, zreal, [2 * m8, nn8])
    ! threads (module threads): a z buffer each (thread 0 has zbuf), and the owned planes
    ! split into nthreads ranges plane_first(t)..plane_first(t+1)-1 for the deposits
    allocate(zbufs(0:nthreads - 1), plane_first(0:nthreads))
    zbufs(0)%p = zbufp
    zbufs(0)%c => zbuf
    zbufs(0)%r => zreal
    do t = 1, nthreads - 1
      zbufs(t)%p = fftw_alloc_complex(m8 * nn8)
      if (.not. c_associated(zbufs(t)%p)) &
           call abort_run('QGRAV: FFTW could not allocate the gravity buffers', 2)
      call c_f_pointer(zbufs(t)%p, zbufs(t)%c, [m8, nn8])
      call c_f_pointer(zbufs(t)%p, zbufs(t)%r, [2 * m8, nn8])
    end do
    do t = 0, nthreads
      plane_first(t) = 1 + (int(local_nz) * t) / nthreads
    end do
    gbuf = fftw_alloc_real(m8 * m8 * m8)
    call c_f_pointer(gbuf, gred, [m8, m8, m8])
    if (.not. (c_associated(cbuf) .and. c_associated(zbufp) .and. c_associated(gbuf) .and. &
         (gsize == 1 .or. c_associated(tbuf)))) &
         call abort_run('QGRAV: FFTW could not allocate the gravity buffers', 2)
    ! The plane plans are made on plane 1 and executed on every plane and on zbuf (new-array
    ! execute): plane offsets are m nn 16 = 32 m NGRAV bytes, a multiple of 64, so every
    ! plane has the SIMD alignment of the first (checked, in case FFTW ever asks for more).
    if (local_nz > 1) then
      if (fftw_alignment_of(rmesh(:, :, 2)) /= fftw_alignment_of(rmesh(:, :, 1))) &
           call abort_run('QGRAV: mesh planes are not equally aligned for FFTW', 2)
    end if

    flags = FFTW_ESTIMATE
    ! x: m rows of one plane, real length nn (in place, rows 2m reals = m complex apart).
    plan_xf = fftw_plan_many_dft_r2c(1_C_INT, [int(nn, C_INT)], int(m, C_INT), &
         rmesh(:, :, 1), [int(2 * m, C_INT)], 1_C_INT, int(2 * m, C_INT), &
         cmesh(:, :, 1), [int(m, C_INT)], 1_C_INT, int(m, C_INT), flags)
    plan_xb = fftw_plan_many_dft_c2r(1_C_INT, [int(nn, C_INT)], int(m, C_INT), &
         cmesh(:, :, 1), [int(m, C_INT)], 1_C_INT, int(m, C_INT), &
         rmesh(:, :, 1), [int(2 * m, C_INT)], 1_C_INT, int(2 * m, C_INT), flags)
    ! Second index of an (m, nn) complex block: stride m, the m columns 1 apart.
    plan_lf = fftw_plan_many_dft(1_C_INT, [int(nn, C_INT)], int(m, C_INT), &
         zbuf, [int(nn, C_INT)], int(m, C_INT), 1_C_INT, &
         zbuf, [int(nn, C_INT)], int(m, C_INT), 1_C_INT, FFTW_FORWARD, flags)
    plan_lb = fftw_plan_many_dft(1_C_INT, [int(nn, C_INT)], int(m, C_INT), &
         zbuf, [int(nn, C_INT)], int(m, C_INT), 1_C_INT, &
         zbuf, [int(nn, C_INT)], int(m, C_INT), 1_C_INT, FFTW_BACKWARD, flags)
    if (.not. (c_associated(plan_xf) .and. c_associated(plan_xb) .and. &
         c_associated(plan_lf) .and. c_associated(plan_lb))) &
         call abort_run('QGRAV: FFTW could not plan the gravity transforms', 2)

    allocate(kfold(nn))
    kfold = [(merge(k, nn + 2 - k, k <= m), k = 1, nn)]
    allocate(zorder(max(int(local_ny), 1)))
    nord = 0
    do fyrow = 1, m
      do k = 1, int(local_ny)
        if (kfold(int(y0) + k) /= fyrow) cycle
        nord = nord + 1
        zorder(nord) = k
      end do
    end do
    allocate(phi(ng + 1, ng + 1, ng + 1))

    ! Who owns which of the planes 1..NGRAV+1 that the interpolation needs.
    allocate(allz(2, 0:gsize - 1), gcounts(0:gsize - 1), gdispls(0:gsize - 1))
    call MPI_Allgather([int(z0), int(local_nz)], 2, MPI_INTEGER, allz, 2, MPI_INTEGER, &
         gcomm, ierr)
    np1sq = (ng + 1) * (ng + 1)
    do r = 0, gsize - 1
      lo = max(allz(1, r) + 1, 1)
      hi = min(allz(1, r) + allz(2, r), ng + 1)
      gcounts(r) = max(hi - lo + 1, 0) * np1sq
      gdispls(r) = (max(min(lo, ng + 2), 1) - 1) * np1sq
    end do
    klo = max(int(z0) + 1, 1)
    khi = min(int(z0 + local_nz), ng + 1)

    green_ok = .false.
    green_split = .false.
    told_off_mesh = .false.
    hcache = -1.0_dp
    first_call = .true.
    ready = .true.
  end subroutine qgrav_setup

  !> Free plans, buffers and the duplicated communicator. Collective.
  subroutine qgrav_release()
    integer :: ierr, k
    if (.not. ready) return
    call fftw_destroy_plan(plan_xf)
    call fftw_destroy_plan(plan_xb)
    call fftw_destroy_plan(plan_lf)
    call fftw_destroy_plan(plan_lb)
    call fftw_free(cbuf)
    call fftw_free(zbufp)
    do k = 1, size(zbufs) - 1
      call fftw_free(zbufs(k)%p)
    end do
    deallocate(zbufs, plane_first)
    call fftw_free(gbuf)
    if (c_associated(tbuf)) call fftw_free(tbuf)
    plan_xf = C_NULL_PTR
    plan_xb = C_NULL_PTR
    plan_lf = C_NULL_PTR
    plan_lb = C_NULL_PTR
    cbuf = C_NULL_PTR
    zbufp = C_NULL_PTR
    gbuf = C_NULL_PTR
    tbuf = C_NULL_PTR
    rmesh => null()
    cmesh => null()
    slab => null()
    zbuf => null()
    zreal => null()
    gred => null()
    deallocate(kfold, zorder, phi, gcounts, gdispls)
    if (allocated(ptype)) then
      do k = 0, gsize - 1
        if (pcnt(k) > 0) call MPI_Type_free(ptype(k), ierr)
        if (scnt(k) > 0) call MPI_Type_free(stype(k), ierr)
      end do
      deallocate(ptype, stype, pcnt, scnt, zdsp)
    end if
    if (allocated(rrad)) deallocate(rrad)
    if (allocated(rho1)) deallocate(rho1)
    if (allocated(gband)) deallocate(gband)
    band_key = -1.0_dp
    call MPI_Comm_free(gcomm, ierr)
    gcomm = MPI_COMM_NULL
    user_comm = MPI_COMM_NULL
    green_ok = .false.
    ready = .false.
  end subroutine qgrav_release

  !> The MPI datatypes of the exchange between the z-slabs of cmesh and the ky-slabs of slab
  !> (P > 1; blocks bz of planes, by of ky-rows as in qgrav_setup). For peer p, both with
  !> their byte offset built in (MPI_ADDRESS_KIND: no 32-bit displacement overflow on big
  !> meshes), so that MPI_Alltoallw gets counts 0/1 and displacements 0:
  !>   ptype(p): in cmesh(m, nn, local_nz), rows y0_p+1..y0_p+ny_p of every owned plane;
  !>   stype(p): in slab(m, local_ny, m), the planes z0_p+1..z0_p+nz_p (contiguous).
  subroutine exchange_types(bz, by)
    integer, intent(in) :: bz, by
    integer :: p, ierr, yp0, nyp, zp0, nzp, tmp
    integer(MPI_ADDRESS_KIND) :: cplx, disp(1)

    allocate(ptype(0:gsize - 1), stype(0:gsize - 1), pcnt(0:gsize - 1), scnt(0:gsize - 1), &
         zdsp(0:gsize - 1))
    cplx = 16
    zdsp = 0
    do p = 0, gsize - 1
      yp0 = min(p * by, nn)
      nyp = min(by, nn - yp0)
      zp0 = min(p * bz, m)
      nzp = min(bz, m - zp0)
      ptype(p) = MPI_DOUBLE_PRECISION
      pcnt(p) = 0
      if (nyp > 0 .and. local_nz > 0) then
        call MPI_Type_create_hvector(int(local_nz), 2 * m * nyp, cplx * m * nn, &
             MPI_DOUBLE_PRECISION, tmp, ierr)
        disp(1) = cplx * m * yp0
        call MPI_Type_create_hindexed(1, [1], disp, tmp, ptype(p), ierr)
        call MPI_Type_free(tmp, ierr)
        call MPI_Type_commit(ptype(p), ierr)
        pcnt(p) = 1
      end if
      stype(p) = MPI_DOUBLE_PRECISION
      scnt(p) = 0
      if (nzp > 0 .and. local_ny > 0) then
        call MPI_Type_contiguous(2 * m * int(local_ny) * nzp, MPI_DOUBLE_PRECISION, tmp, ierr)
        disp(1) = cplx * m * local_ny * zp0
        call MPI_Type_create_hindexed(1, [1], disp, tmp, stype(p), ierr)
        call MPI_Type_free(tmp, ierr)
        call MPI_Type_commit(stype(p), ierr)
        scnt(p) = 1
      end if
    end do
  end subroutine exchange_types

  !> QGRAV (spec §6): potential and acceleration of all n particles; identical on every rank.
  !> Collective over the communicator of qgrav_setup; every rank passes the same particles.
  subroutine qgrav(n, x, y, z, am, ngr, box, t, gx, gy, gz, grpot, npout, selfcorr, verbose)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n)
    integer,  intent(inout) :: ngr       !< gravity mode (spec §6.1); 21 -> 1, 29x -> 9x
    real(dp), intent(inout) :: box(9)    !< xgrmin,xgrmax,ygrmin,ygrmax,zgrmin,zgrmax,x/y/zgrlim
    real(dp), intent(in)    :: t         !< time (NGR = 21 switch at TGR)
    real(dp), intent(out)   :: gx(n), gy(n), gz(n), grpot(n)
    integer,  intent(out)   :: npout     !< particles off the mesh
    logical,  intent(in)    :: selfcorr  !< subtract each particle's own-cloud interaction
    logical,  intent(in)    :: verbose   !< rank 0 prints the messages of spec §10.11
    real(dp) :: h(3), gmin(3)
    logical :: to_fixed

    call check_call(ngr)
    gx = 0.0_dp
    gy = 0.0_dp
    gz = 0.0_dp
    grpot = 0.0_dp
    npout = 0
    if (n < 1) return

    call begin_call(n, x, y, z, am, ngr, box, t, verbose, h, gmin, to_fixed)
    ! The spectrum depends on the spacing only: recompute when it changed (always for a
    ! moving box, never for a fixed one).
    if (.not. green_ok .or. green_split .or. any(abs(h - hcache) > 0.0_dp)) then
      call announce_green(verbose)
      call green_spectrum(h)
    end if

    call deposit(n, x, y, z, am, h, gmin)
    call convolve()
    call gather_mesh(phi)

    call interpolate_shared(n, x, y, z, am, h, gmin, selfcorr, gx, gy, gz, grpot, npout)
    if (npout > 0) call off_grid(n, x, y, z, am, h, gmin, gx, gy, gz, grpot, npout, verbose)
    call end_call(ngr, to_fixed, verbose)
  end subroutine qgrav

  !> Stop unless the plans exist and NGR asks for gravity.
  subroutine check_call(ngr)
    integer, intent(in) :: ngr
    character(len=80) :: msg
    if (.not. ready) call abort_run('QGRAV: qgrav_setup was not called', 2)
    if (ngr < 1) then
      write(msg, '(a,i0,a)') 'QGRAV: NGR=', ngr, ' means no gravity; qgrav must not be called'
      call abort_run(trim(msg), 2)
    end if
  end subroutine check_call

  !> The box of this call (select_box, with its messages of spec §10.11) and its geometry.
  subroutine begin_call(n, x, y, z, am, ngr, box, t, verbose, h, gmin, to_fixed)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n), t
    integer,  intent(inout) :: ngr
    real(dp), intent(inout) :: box(9)
    logical,  intent(in)    :: verbose
    real(dp), intent(out)   :: h(3), gmin(3)
    logical,  intent(out)   :: to_fixed
    call select_box(n, x, y, z, am, ngr, box, t, verbose, to_fixed)
    if (ngr > 1 .and. verbose .and. grank == 0) then
      write(output_unit, '(a)') ' QGRAV: MESH HAS BEEN ADJUSTED:'
      write(output_unit, '(6a12)') '   XGRMIN   ', '   XGRMAX   ', '   YGRMIN   ', &
           '   YGRMAX   ', '   ZGRMIN   ', '   ZGRMAX   '
      write(output_unit, '(6es12.4)') box(1:6)
      flush(output_unit)
    end if

    call geometry(box, h, gmin)

    if (first_call .and. verbose .and. grank == 0) then
      write(output_unit, '(a)') ' QGRAV: INITIALIZING GT'
      flush(output_unit)
    end if
    first_call = .false.
  end subroutine begin_call

  subroutine announce_green(verbose)
    logical, intent(in) :: verbose
    if (verbose .and. grank == 0) then
      write(output_unit, '(a)') ' QGRAV: Calculating GREENT'
      flush(output_unit)
    end if
  end subroutine announce_green

  !> NGR = 21 after TGR becomes NGR = 1 at the end of the call (spec §6.1).
  subroutine end_call(ngr, to_fixed, verbose)
    integer, intent(inout) :: ngr
    logical, intent(in)    :: to_fixed, verbose
    if (.not. to_fixed) return
    ngr = 1
    if (verbose .and. grank == 0) then
      write(output_unit, '(a,i0)') ' QGRAV: NGR HAS CHANGED TO ', ngr
      flush(output_unit)
    end if
  end subroutine end_call

  !> §6.2 geometry of the box: spacing h = (max - min)/(NGRAV - 2.2) and node 1 at
  !> gmin = min - 1.1 h, per dimension (stops on an empty or non-finite box).
  subroutine geometry(box, h, gmin)
    real(dp), intent(in)  :: box(9)
    real(dp), intent(out) :: h(3), gmin(3)
    call check_extent(box(1), box(2), 'x')
    call check_extent(box(3), box(4), 'y')
    call check_extent(box(5), box(6), 'z')
    h = [box(2) - box(1), box(4) - box(3), box(6) - box(5)] / (real(ng, dp) - 2.2_dp)
    gmin = [box(1), box(3), box(5)] - 1.1_dp * h
  end subroutine geometry

  !> Stop with a one-line message when a box side is empty or not finite.
  subroutine check_extent(lo, hi, axis)
    real(dp), intent(in) :: lo, hi
    character(len=1), intent(in) :: axis
    character(len=120) :: msg
    if (.not. (hi > lo) .or. hi - lo > huge(1.0_dp)) then
      write(msg, '(5a,es12.4,3a,es12.4,a)') 'QGRAV: empty or non-finite gravity box in ', &
           axis, ' (', axis, 'grmin=', lo, ', ', axis, 'grmax=', hi, ')'
      call abort_run(trim(msg), 2)
    end if
  end subroutine check_extent

  !> §6.1: box selection by NGR. to_fixed: NGR = 21 after TGR, to become 1 at the end of the
  !> call. NGR 290-299 becomes 90-99 here (same call) once a particle crosses its LIM box.
  subroutine select_box(n, x, y, z, am, ngr, box, t, verbose, to_fixed)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n)
    integer,  intent(inout) :: ngr
    real(dp), intent(inout) :: box(9)
    real(dp), intent(in)    :: t
    logical,  intent(in)    :: verbose
    logical,  intent(out)   :: to_fixed
    logical :: crossed(3)
    real(dp) :: pm, amtot
    integer :: d

    to_fixed = .false.
    if (ngr > 1) then
      box(1) = minval(x); box(2) = maxval(x)
      box(3) = minval(y); box(4) = maxval(y)
      box(5) = minval(z); box(6) = maxval(z)
    end if
    if (ngr == 21 .and. t > tgr) then
      box(1:5:2) = -box(7:9)
      box(2:6:2) = box(7:9)
      to_fixed = .true.
    end if
    crossed = .false.
    if (ngr > 89) then
      do d = 1, 3
        crossed(d) = box(2 * d) > box(6 + d) .or. box(2 * d - 1) < -box(6 + d)
      end do
      if (any(crossed) .and. ngr > 200 .and. ngr < 300) then
        ngr = ngr - 200
        if (verbose .and. grank == 0) then
          write(output_unit, '(a,i0)') ' QGRAV: NGR HAS CHANGED TO ', ngr
          flush(output_unit)
        end if
      end if
    end if
    if ((ngr >= 90 .and. ngr <= 99) .or. ngr == 398) then
      pm = 0.5_dp * (1.0_dp - real(mod(ngr, 100), dp) / 100.0_dp)
      ! B6: the total mass once, for every flagged dimension.
      amtot = sum(am)
      if (amtot > 0.0_dp) then
        if (crossed(1)) call mass_cut(n, x, am, amtot, pm, box(7), box(1), box(2))
        if (crossed(2)) call mass_cut(n, y, am, amtot, pm, box(8), box(3), box(4))
        if (crossed(3)) call mass_cut(n, z, am, amtot, pm, box(9), box(5), box(6))
      end if
    end if
    if (ngr == 398) then
      do d = 1, 3
        box(2 * d - 1) = max(box(2 * d - 1), -2.0_dp * box(6 + d))
        box(2 * d) = min(box(2 * d), 2.0_dp * box(6 + d))
      end do
    end if
  end subroutine select_box

  !> §6.1 step 4 for one dimension: cut the mass fraction pm from each side that crossed
  !> +-lim, using a NAMX-bin mass histogram over the current [lo, hi].
  pure subroutine mass_cut(n, c, am, amtot, pm, lim, lo, hi)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: c(n), am(n), amtot, pm, lim
    real(dp), intent(inout) :: lo, hi
    real(dp) :: amx(namx), cum, width, newlo, newhi
    integer :: ip, ib, bl, br

    width = hi - lo
    if (.not. (width > 0.0_dp)) return
    amx = 0.0_dp
    do ip = 1, n
      ib = min(int((c(ip) - lo) * real(namx, dp) / width) + 1, namx)
      ib = max(ib, 1)
      amx(ib) = amx(ib) + am(ip)
    end do
    ! First bin from the left (right) where the cumulative fraction exceeds pm; when none
    ! does the scan runs out at NAMX+1 (0), as the original's loops do.
    bl = namx + 1
    cum = 0.0_dp
    do ib = 1, namx
      cum = cum + amx(ib)
      if (cum / amtot > pm) then
        bl = ib
        exit
      end if
    end do
    br = 0
    cum = 0.0_dp
    do ib = namx, 1, -1
      cum = cum + amx(ib)
      if (cum / amtot > pm) then
        br = ib
        exit
      end if
    end do
    newlo = lo + real(bl - 1, dp) * width / real(namx, dp)
    newhi = lo + real(br, dp) * width / real(namx, dp)
    if (hi > lim) then
      if (newhi > lim) then
        hi = newhi
      else
        hi = lim
      end if
    end if
    if (lo < -lim) then
      if (newlo < -lim) then
        lo = newlo
      else
        lo = -lim
      end if
    end if
  end subroutine mass_cut

  !> §6.2: mesh cell of one coordinate. inside when 1 <= I <= NGRAV-1, i.e. 1 <= xi < NGRAV
  !> (tested on the real value so far-away or NaN coordinates cannot overflow INT).
  pure subroutine locate(c, cmin, h, i, f, inside)
    real(dp), intent(in)  :: c, cmin, h
    integer,  intent(out) :: i
    real(dp), intent(out) :: f
    logical,  intent(out) :: inside
    real(dp) :: xi
    xi = (c - cmin) / h + 1.0_dp
    inside = xi >= 1.0_dp .and. xi < real(ng, dp)
    if (inside) then
      i = int(xi)
      f = xi - real(i, dp)
    else
      i = 0
      f = 0.0_dp
    end if
  end subroutine locate

  !> All three cells of particle (xp, yp, zp); inside only when inside in every dimension.
  pure subroutine locate3(xp, yp, zp, h, gmin, ijk, f, inside)
    real(dp), intent(in)  :: xp, yp, zp, h(3), gmin(3)
    integer,  intent(out) :: ijk(3)
    real(dp), intent(out) :: f(3)
    logical,  intent(out) :: inside
    logical :: ok(3)
    call locate(xp, gmin(1), h(1), ijk(1), f(1), ok(1))
    call locate(yp, gmin(2), h(2), ijk(2), f(2), ok(2))
    call locate(zp, gmin(3), h(3), ijk(3), f(3), ok(3))
    inside = all(ok)
  end subroutine locate3

  !> §6.3: transform of G on the doubled mesh into gred (scaled by 4 pi / NNGRAV^3, which
  !> replaces the original's 4 pi on the masses and 1/NNGRAV^3 on Phi), and the near-field
  !> table of 4 pi G for the self terms.
  !> G(a) depends on d = min(a-1, NNGRAV+1-a): even, G(j) = G(NNGRAV-j) (j = a-1), in every
  !> dimension. Its DFT is then sum_j G(j) cos(2 pi j k/NNGRAV) = G(0) + (-1)^k G(NNGRAV/2)
  !> + 2 sum_{0<j<NNGRAV/2} G(j) cos(pi j k/(NNGRAV/2)), which is FFTW's REDFT00 of size
  !> m = NNGRAV/2+1 on the nodes a = 1..m (where d = a-1), real and even in k as well.
  !> The 3-D DCT-I of the m^3 octant is the full 3-D r2c of G (the real part the old code
  !> kept; the imaginary part was round-off) at 1/8 of the points. Every rank computes all
  !> of it (the same bits on every rank).
  subroutine green_spectrum(h)
    real(dp), intent(in) :: h(3)
    real(dp) :: rc, dz2, dy2, dx, r
    integer :: a, b, c, da, db, dc

    rc = sqrt((h(1)**2 + h(2)**2 + h(3)**2) / 3.0_dp)
    !$omp parallel do schedule(static) private(dz2, dy2, dx, r, b, a)
    do c = 1, m
      dz2 = (real(c - 1, dp) * h(3))**2
      do b = 1, m
        dy2 = (real(b - 1, dp) * h(2))**2
        do a = 1, m
          dx = real(a - 1, dp) * h(1)
          r = sqrt(dx * dx + dy2 + dz2) + rtiny
          gred(a, b, c) = -1.0_dp / (fourpi * r)
        end do
      end do
    end do
    !$omp end parallel do
    gred(1, 1, 1) = -1.0_dp / (pi * rc)

    call dct1_3d(gred)
    gred = gred * (fourpi / real(nn, dp)**3)

    do dc = 0, 2
      do db = 0, 2
        do da = 0, 2
          r = sqrt((da * h(1))**2 + (db * h(2))**2 + (dc * h(3))**2) + rtiny
          gnear(da, db, dc) = -1.0_dp / r
        end do
      end do
    end do
    gnear(0, 0, 0) = -4.0_dp / rc
    hcache = h
    green_ok = .true.
    green_split = .false.
  end subroutine green_spectrum

  !> In place, the 3-D DCT-I of g (FFTW's REDFT00 of size m in every dimension, unnormalised)
  !> as the r2c transform of the even extension of every line: e = (v(1..m), v(m-1..2)),
  !> length nn, whose transform is real, Re E(k) = DCT-I(v)(k), k = 1..m. Lines go m at a time
  !> through e = the z-stage scratch of the thread (free here; FFTW-aligned like the mesh planes,
  !> so every thread's lines are transformed alike) with plan_xf; one pass per dimension, its
  !> planes in threads. (FFTW 3.3.10's own REDFT00 plans allocate a buffer per line: 1.5 ms of
  !> malloc per spectrum at NGRAV = 64, and a moving box needs one at every QGRAV call.)
  subroutine dct1_3d(g)
    real(C_DOUBLE), intent(inout) :: g(m, m, m)
    integer :: b, c
    ! x lines g(:, b, c), then y lines g(a, :, c), then z lines g(a, b, :)
    !$omp parallel do schedule(static)
    do c = 1, m
      call dct1_rows(g(:, :, c))
    end do
    !$omp end parallel do
    !$omp parallel do schedule(static)
    do c = 1, m
      call dct1_columns(g(:, :, c))
    end do
    !$omp end parallel do
    !$omp parallel do schedule(static)
    do b = 1, m
      call dct1_columns(g(:, b, :))
    end do
    !$omp end parallel do
  end subroutine dct1_3d

  !> DCT-I along the first index of s(k, b), k = 1..m, for every b (the x pass of dct1_3d).
  subroutine dct1_rows(s)
    real(C_DOUBLE), intent(inout) :: s(:, :)
    real(C_DOUBLE), pointer, contiguous :: e(:, :)
    integer :: b
    e => zbufs(thread_id())%r
    do b = 1, m
      e(1:m, b) = s(:, b)
      e(m + 1:nn, b) = s(m - 1:2:-1, b)
    end do
    call fftw_execute_dft_r2c(plan_xf, e, zbufs(thread_id())%c)
    do b = 1, m
      s(:, b) = e(1:2 * m - 1:2, b)
    end do
  end subroutine dct1_rows

  !> DCT-I along the second index of s(a, k), k = 1..m, for every a (a y or z pass of
  !> dct1_3d): the even extensions go into the columns of the thread's scratch, one r2c of
  !> plan_xf.
  subroutine dct1_columns(s)
    real(C_DOUBLE), intent(inout) :: s(:, :)
    real(C_DOUBLE), pointer, contiguous :: e(:, :)
    integer :: k
    e => zbufs(thread_id())%r
    do k = 1, m
      e(k, 1:m) = s(:, k)
    end do
    do k = m + 1, nn
      e(k, 1:m) = s(:, nn + 2 - k)
    end do
    call fftw_execute_dft_r2c(plan_xf, e, zbufs(thread_id())%c)
    do k = 1, m
      s(:, k) = e(2 * k - 1, 1:m)
    end do
  end subroutine dct1_columns

  !> §6.4: cloud-in-cell masses (not densities) into the owned z-planes. Every rank visits
  !> all particles in order, so each node's sum is the same as on a single rank.
  subroutine deposit(n, x, y, z, am, h, gmin)
    integer,  intent(in) :: n
    real(dp), intent(in) :: x(n), y(n), z(n), am(n), h(3), gmin(3)
    integer :: t
    ! threads: each owns a range of the planes and visits all particles in order, so each
    ! node's sum is the same as with one thread (as with the ranks)
    !$omp parallel do schedule(static, 1)
    do t = 0, nthreads - 1
      call deposit_planes(plane_first(t), plane_first(t + 1) - 1)
    end do
    !$omp end parallel do
  contains
    subroutine deposit_planes(kla, klb)
      integer, intent(in) :: kla, klb
      integer :: ip, ijk(3), p, q, r, kl
      real(dp) :: f(3), wx(0:1), wy(0:1), wz
      logical :: inside
      if (klb < kla) return
      ! Rows y <= m of the planes: the masses and the zero x padding that the r2c reads;
      ! convolve zeroes the rows y > m itself.
      rmesh(:, 1:m, kla:klb) = 0.0_dp
      do ip = 1, n
        ! z first: a particle whose two planes are both another rank's (thread's) is skipped
        ! before its x and y cells are computed (the same values as locate3)
        call locate(z(ip), gmin(3), h(3), ijk(3), f(3), inside)
        if (.not. inside) cycle
        if (ijk(3) + 1 <= z0 + kla - 1 .or. ijk(3) > z0 + klb) cycle
        call locate(x(ip), gmin(1), h(1), ijk(1), f(1), inside)
        if (.not. inside) cycle
        call locate(y(ip), gmin(2), h(2), ijk(2), f(2), inside)
        if (.not. inside) cycle
        wx = [1.0_dp - f(1), f(1)]
        wy = [1.0_dp - f(2), f(2)]
        do r = 0, 1
          kl = ijk(3) + r - int(z0)
          if (kl < kla .or. kl > klb) cycle
          wz = am(ip) * merge(f(3), 1.0_dp - f(3), r == 1)
          do q = 0, 1
            do p = 0, 1
              rmesh(ijk(1) + p, ijk(2) + q, kl) = rmesh(ijk(1) + p, ijk(2) + q, kl) &
                   + wx(p) * wy(q) * wz
            end do
          end do
        end do
      end do
    end subroutine deposit_planes
  end subroutine deposit

  !> §6.4: Phi = IFFT[FFT(4 pi M) FFT(G)] / NNGRAV^3 on the nodes 1..m, in place in rmesh,
  !> by the pruned transform of the header. In: the source on rmesh(1:m, 1:m, :) of the owned
  !> planes, zero in rmesh(m+1:nn, 1:m, :). Out: the result in rmesh(1:m, 1:m, :); the rest of
  !> the buffer is garbage. Collective when P > 1 (the two transposes).
  subroutine convolve(spectrum)
    real(C_DOUBLE), intent(in), optional, target :: spectrum(m, m, m)  !< instead of gred
    real(C_DOUBLE), pointer, contiguous :: g(:, :, :)
    integer :: kl, jl, ierr, k
    g => gred
    if (present(spectrum)) g => spectrum

    ! x then y, plane by plane (in cache); rows y > m are zero before the y transform.
    ! (Zeroing and copies go through the real views: plain contiguous double loops.)
    ! (The planes, and the ky of the z stage, are independent: threads share them out; FFTW's
    ! new-array execute is thread-safe, and each thread has its own z buffer.)
    !$omp parallel do schedule(static)
    do kl = 1, int(local_nz)
      call fftw_execute_dft_r2c(plan_xf, rmesh(:, :, kl), cmesh(:, :, kl))
      rmesh(:, m + 1:nn, kl) = 0.0_dp
      call fftw_execute_dft(plan_lf, cmesh(:, :, kl), cmesh(:, :, kl))
    end do
    !$omp end parallel do
    if (gsize > 1) call MPI_Alltoallw(cmesh, pcnt, zdsp, ptype, slab, scnt, zdsp, stype, &
         gcomm, ierr)

    ! z, one ky at a time (z_block), from slab(:, ky, z): cmesh itself on one rank; in the
    ! order zorder (cache reuse of the Green's octant)
    !$omp parallel do schedule(static) private(jl)
    do k = 1, int(local_ny)
      jl = zorder(k)
      call z_block(m * int(local_ny), m * (jl - 1), slab, zbufs(thread_id())%c, g, &
           kfold(int(y0) + jl))
    end do
    !$omp end parallel do

    if (gsize > 1) call MPI_Alltoallw(slab, scnt, zdsp, stype, cmesh, pcnt, zdsp, ptype, &
         gcomm, ierr)
    ! y then x back, plane by plane; x only for the rows y <= m that are read.
    !$omp parallel do schedule(static)
    do kl = 1, int(local_nz)
      call fftw_execute_dft(plan_lb, cmesh(:, :, kl), cmesh(:, :, kl))
      call fftw_execute_dft_c2r(plan_xb, cmesh(:, :, kl), rmesh(:, :, kl))
    end do
    !$omp end parallel do
  end subroutine convolve

  !> The z stage of convolve for one ky: the columns src(off+1:off+m, z), z = 1..m (all kx),
  !> zero padded to nn in zc, transformed along z, multiplied by the Green's spectrum
  !> (§6.4, B1: exactly the kx = 1..m half spectrum; ky mirrored to fy, kz by kfold),
  !> transformed back; z <= m goes back into src. Explicit-shape dummies (no aliasing) so
  !> that the copies and the product compile to plain vector loops.
  subroutine z_block(ld, off, src, zc, g, fy)
    integer, intent(in) :: ld, off, fy
    complex(C_DOUBLE_COMPLEX), intent(inout) :: src(ld, m)
    complex(C_DOUBLE_COMPLEX), intent(inout) :: zc(m, nn)
    real(C_DOUBLE), intent(in) :: g(m, m, m)
    integer :: kz
    zc(:, 1:m) = src(off + 1:off + m, :)
    zc(:, m + 1:nn) = (0.0_dp, 0.0_dp)
    call fftw_execute_dft(plan_lf, zc, zc)
    do kz = 1, nn
      zc(:, kz) = zc(:, kz) * g(:, fy, kfold(kz))
    end do
    call fftw_execute_dft(plan_lb, zc, zc)
    src(off + 1:off + m, :) = zc(:, 1:m)
  end subroutine z_block

  !> Mesh planes 1..NGRAV+1 (nodes 1..NGRAV+1 in x and y) of rmesh onto every rank
  !> (the potential Phi for QGRAV, R for QGRAVRAD).
  subroutine gather_mesh(dest)
    real(dp), intent(inout) :: dest(ng + 1, ng + 1, ng + 1)
    integer :: k, ierr
    do k = klo, khi
      dest(:, :, k) = rmesh(1:ng + 1, 1:ng + 1, k - int(z0))
    end do
    if (gsize > 1) call MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, dest, gcounts, &
         gdispls, MPI_DOUBLE_PRECISION, gcomm, ierr)
  end subroutine gather_mesh

  !> interpolate on P ranks: each rank interpolates a contiguous share of the particles
  !> (ranks in order, ceil(n/P) each), then the shares of gx, gy, gz, grpot are gathered
  !> onto every rank and npout summed. Every particle's values come from the same
  !> arithmetic on the same replicated phi whichever rank computes them, so the outputs are
  !> the same bits on every rank and for every P (2 ranks: QGRAV 13.3 -> 11.6 ms per call at 97.7k).
  !> Collective when P > 1.
  !> self_long present: the long-range mesh of qgrav_long (interpolate_long, selfcorr unused).
  subroutine interpolate_shared(n, x, y, z, am, h, gmin, selfcorr, gx, gy, gz, grpot, npout, &
       self_long)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n), h(3), gmin(3)
    logical,  intent(in)    :: selfcorr
    real(dp), intent(inout) :: gx(n), gy(n), gz(n), grpot(n)
    integer,  intent(inout) :: npout
    real(dp), intent(in), optional :: self_long  !< qgrav_long's mesh: its self potential
    integer :: share, r, ierr, counts(0:gsize - 1), displs(0:gsize - 1)
    share = (n - 1) / gsize + 1
    do r = 0, gsize - 1
      displs(r) = min(r * share, n)
      counts(r) = min(share, n - displs(r))
    end do
    if (present(self_long)) then
      call interpolate_long(n, x, y, z, am, h, gmin, self_long, gx, gy, gz, grpot, npout, &
           displs(grank) + 1, displs(grank) + counts(grank))
    else
      call interpolate(n, x, y, z, am, h, gmin, selfcorr, gx, gy, gz, grpot, npout, &
           displs(grank) + 1, displs(grank) + counts(grank))
    end if
    if (gsize == 1) return
    call MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, gx, counts, displs, &
         MPI_DOUBLE_PRECISION, gcomm, ierr)
    call MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, gy, counts, displs, &
         MPI_DOUBLE_PRECISION, gcomm, ierr)
    call MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, gz, counts, displs, &
         MPI_DOUBLE_PRECISION, gcomm, ierr)
    call MPI_Allgatherv(MPI_IN_PLACE, 0, MPI_DATATYPE_NULL, grpot, counts, displs, &
         MPI_DOUBLE_PRECISION, gcomm, ierr)
    call MPI_Allreduce(MPI_IN_PLACE, npout, 1, MPI_INTEGER, MPI_SUM, gcomm, ierr)
  end subroutine interpolate_shared

  !> §6.5: CIC interpolation of Phi and of the central-difference mesh forces
  !> F_x(a) = (Phi(a-1) - Phi(a+1))/(2HX), zero on a = 1 (likewise y; z zero on plane 1, B2).
  !> selfcorr: subtract the particle's interaction with its own cloud (self_terms).
  subroutine interpolate(n, x, y, z, am, h, gmin, selfcorr, gx, gy, gz, grpot, npout, i1, i2)
    integer,  intent(in)    :: n, i1, i2   !< particles i1..i2 (the rest is not touched)
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n), h(3), gmin(3)
    logical,  intent(in)    :: selfcorr
    real(dp), intent(inout) :: gx(n), gy(n), gz(n), grpot(n)
    integer,  intent(inout) :: npout
    integer :: ip, ijk(3)
    real(dp) :: f(3), sp, sx, sy, sz, inv2h(3), s(4)
    logical :: inside

    inv2h = 0.5_dp / h
    !$omp parallel do schedule(static) private(ijk, f, sp, sx, sy, sz, s, inside) &
    !$omp reduction(+:npout)
    do ip = i1, i2
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (.not. inside) then
        npout = npout + 1
        cycle
      end if
      call cic_sums(phi, ijk, f, sp, sx, sy, sz)
      grpot(ip) = sp
      gx(ip) = sx * inv2h(1)
      gy(ip) = sy * inv2h(2)
      gz(ip) = sz * inv2h(3)
      if (selfcorr) then
        s = self_terms(ijk, f, h) * am(ip)
        grpot(ip) = grpot(ip) - s(1)
        gx(ip) = gx(ip) - s(2)
        gy(ip) = gy(ip) - s(3)
        gz(ip) = gz(ip) - s(4)
      end if
    end do
    !$omp end parallel do
  end subroutine interpolate

  !> §6.5 CIC sums at cell ijk (fractions f) of grid g (1:ng+1 per dimension): sp, the sum
  !> of w g over the 8 nodes, and sx, sy, sz, the sums of w times the central differences
  !> g(a-1) - g(a+1) (likewise in b and c), a difference across the lower face (index 1)
  !> left out (B2). interpolate (QGRAV: phi) and qgravrad (rrad, strict cells) share it.
  pure subroutine cic_sums(g, ijk, f, sp, sx, sy, sz)
    real(dp), intent(in)  :: g(:, :, :)
    integer,  intent(in)  :: ijk(3)
    real(dp), intent(in)  :: f(3)
    real(dp), intent(out) :: sp, sx, sy, sz
    real(dp) :: wx(0:1), wy(0:1), wz(0:1), w
    integer :: p, q, r, a, b, c
    wx = [1.0_dp - f(1), f(1)]
    wy = [1.0_dp - f(2), f(2)]
    wz = [1.0_dp - f(3), f(3)]
    sp = 0.0_dp
    sx = 0.0_dp
    sy = 0.0_dp
    sz = 0.0_dp
    do r = 0, 1
      c = ijk(3) + r
      do q = 0, 1
        b = ijk(2) + q
        do p = 0, 1
          a = ijk(1) + p
          w = wx(p) * wy(q) * wz(r)
          sp = sp + w * g(a, b, c)
          if (a > 1) sx = sx + w * (g(a - 1, b, c) - g(a + 1, b, c))
          if (b > 1) sy = sy + w * (g(a, b - 1, c) - g(a, b + 1, c))
          if (c > 1) sz = sz + w * (g(a, b, c - 1) - g(a, b, c + 1))
        end do
      end do
    end do
  end subroutine cic_sums

  !> Self terms per unit mass: [potential, gx, gy, gz] that a particle in cell ijk with
  !> fractions f gets from its own CIC cloud through the mesh (4piG = gnear).
  !> Potential: sum_{a,b in the 8 nodes} w_a w_b 4piG(a-b); separable into offset patterns
  !> d in {0,1}^3 weighted by prod_dims P(d), P(0) = (1-f)^2+f^2, P(1) = 2f(1-f).
  !> Force along x: (1/2HX) sum_{a,b} m(a) w_a w_b [4piG(a-1-b) - 4piG(a+1-b)] times the
  !> y, z pattern weights, m(a) = 0 on node 1 (the mesh force is zero there, §6.5).
  !> Without the mask the x sum vanishes identically: the pair (a,b) = (I+1,I) gives
  !> w0 w1 [G(0) - G(2)], the pair (I,I+1) gives w0 w1 [G(2) - G(0)], and a = b gives
  !> G(1) - G(1), because G is even. So the self force is exactly zero for I, J, K >= 2.
  !> In a first cell (I = 1, possible when the box is narrower than the particle extent:
  !> NGR = 1, 21 after TGR, 9x, 398) only node 2 has a stencil, and the x sum is
  !> w0 w1 [G(0) - G(2)]; that is what is computed (likewise y, z).
  pure function self_terms(ijk, f, h) result(s)
    integer,  intent(in) :: ijk(3)
    real(dp), intent(in) :: f(3), h(3)
    real(dp) :: s(4)
    real(dp) :: pat(0:1, 3), edge
    integer :: d, p1, p2

    do d = 1, 3
      pat(0, d) = (1.0_dp - f(d))**2 + f(d)**2
      pat(1, d) = 2.0_dp * f(d) * (1.0_dp - f(d))
    end do
    s = 0.0_dp
    do d = 0, 1
      do p2 = 0, 1
        do p1 = 0, 1
          s(1) = s(1) + gnear(p1, p2, d) * pat(p1, 1) * pat(p2, 2) * pat(d, 3)
        end do
      end do
    end do
    if (all(ijk >= 2)) return
    ! p1, p2: offset patterns of the two transverse dimensions, in increasing order.
    do p2 = 0, 1
      do p1 = 0, 1
        if (ijk(1) < 2) then
          edge = f(1) * (1.0_dp - f(1)) * (gnear(0, p1, p2) - gnear(2, p1, p2))
          s(2) = s(2) + edge * pat(p1, 2) * pat(p2, 3)
        end if
        if (ijk(2) < 2) then
          edge = f(2) * (1.0_dp - f(2)) * (gnear(p1, 0, p2) - gnear(p1, 2, p2))
          s(3) = s(3) + edge * pat(p1, 1) * pat(p2, 3)
        end if
        if (ijk(3) < 2) then
          edge = f(3) * (1.0_dp - f(3)) * (gnear(p1, p2, 0) - gnear(p1, p2, 2))
          s(4) = s(4) + edge * pat(p1, 1) * pat(p2, 2)
        end if
      end do
    end do
    s(2:4) = s(2:4) * 0.5_dp / h
  end function self_terms

  !> §6.6: monopole of the inside mass for the particles off the mesh, and the reaction
  !> (the same additions) on every inside particle. Outside particles do not feel each other.
  subroutine off_grid(n, x, y, z, am, h, gmin, gx, gy, gz, grpot, npout, verbose)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n), h(3), gmin(3)
    real(dp), intent(inout) :: gx(n), gy(n), gz(n), grpot(n)
    integer,  intent(in)    :: npout
    logical,  intent(in)    :: verbose
    real(dp) :: amin, cm(3), d(3), rip, rip3, dpot, dg(3), f(3)
    integer :: ip, ijk(3)
    logical :: inside

    amin = 0.0_dp
    cm = 0.0_dp
    do ip = 1, n
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (.not. inside) cycle
      amin = amin + am(ip)
      cm = cm + am(ip) * [x(ip), y(ip), z(ip)]
    end do
    if (amin > 0.0_dp) cm = cm / amin
    if (verbose .and. grank == 0) then
      write(output_unit, '(a,i0,a,es14.6)') ' QGRAV: NPOUT= ', npout, '  AMIN= ', amin
      if (npout > n / 5) write(output_unit, '(a)') ' WARNING!!!!! In qgrav:NPOUT.GT.N/5  ???'
      flush(output_unit)
    end if
    if (.not. (amin > 0.0_dp)) return   ! nothing on the mesh: no monopole, no reaction

    dpot = 0.0_dp
    dg = 0.0_dp
    do ip = 1, n
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (inside) cycle
      d = [x(ip), y(ip), z(ip)] - cm
      rip = sqrt(d(1)**2 + d(2)**2 + d(3)**2)
      rip3 = rip**3
      grpot(ip) = -amin / rip
      gx(ip) = -amin * d(1) / rip3
      gy(ip) = -amin * d(2) / rip3
      gz(ip) = -amin * d(3) / rip3
      dpot = dpot - am(ip) / rip
      dg = dg + am(ip) * d / rip3
    end do
    do ip = 1, n
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (.not. inside) cycle
      grpot(ip) = grpot(ip) + dpot
      gx(ip) = gx(ip) + dg(1)
      gy(ip) = gy(ip) + dg(2)
      gz(ip) = gz(ip) + dg(3)
    end do
  end subroutine off_grid

  !> QGRAV's long-range part for NGRADH = 1 (module gravity_short adds the short range).
  !> The same box logic (NGR, spec §6.1), geometry, pruned FFT and decomposition as QGRAV, with
  !>   the Green's function of the Gaussian-filtered potential, -erf(r/(2 rs))/r (Hockney &
  !>     Eastwood 1988; Springel 2005, sect. 3: the TreePM split), rs = rs_cells max(HX, HY, HZ),
  !>     made exactly -1/r beyond rc = cut_in_rs rs (long_range_pair);
  !>   triangular-shaped-cloud (TSC) masses on 27 nodes, the TSC window deconvolved twice in
  !>     the spectrum (assignment and interpolation), so the mesh pair force follows the
  !>     filtered one down to ~rs;
  !>   Phi_i = sum_c w_ic Phi_c and g_i = -sum_c grad w_ic Phi_c: the force is the exact gradient
  !>     of W = (1/2) sum m_i Phi_i in a fixed box (energy conserving; the position-dependent
  !>     self-interaction of a cloud leaves a small self force, so momentum is conserved to
  !>     the mesh accuracy, not to round-off);
  !>   the constant self term -m_i phi_l(0) taken out of Phi_i;
  !>   particles off the mesh (NGR = 1, 9x, 398 boxes): the inside mass as a monopole of the
  !>     same filtered potential, with the reaction on the inside particles, and the filtered
  !>     pair potential between every two outside particles (exact); said once in the log.
  !> rs is returned for the short-range sum. Collective; outputs identical on every rank.
  subroutine qgrav_long(n, x, y, z, am, ngr, box, t, rs_cells, cut_in_rs, gx, gy, gz, grpot, &
       npout, rs, verbose)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n)
    integer,  intent(inout) :: ngr
    real(dp), intent(inout) :: box(9)
    real(dp), intent(in)    :: t
    real(dp), intent(in)    :: rs_cells   !< the split scale in mesh cells
    real(dp), intent(in)    :: cut_in_rs  !< the pair cut rc in units of rs (long_range_pair)
    real(dp), intent(out)   :: gx(n), gy(n), gz(n), grpot(n)
    integer,  intent(out)   :: npout
    real(dp), intent(out)   :: rs         !< the split scale used
    logical,  intent(in)    :: verbose
    real(dp) :: h(3), gmin(3), rc, self, dself
    logical :: to_fixed

    call check_call(ngr)
    gx = 0.0_dp
    gy = 0.0_dp
    gz = 0.0_dp
    grpot = 0.0_dp
    npout = 0
    rs = 0.0_dp
    if (n < 1) return
    call begin_call(n, x, y, z, am, ngr, box, t, verbose, h, gmin, to_fixed)
    rs = rs_cells * maxval(h)
    rc = cut_in_rs * rs
    if (.not. green_ok .or. .not. green_split .or. any(abs(h - hcache) > 0.0_dp) .or. &
         rs /= rs_cache .or. rc /= rc_cache) then
      call announce_green(verbose)
      call green_long_spectrum(h, rs, rc, gred)
      hcache = h
      rs_cache = rs
      rc_cache = rc
      green_ok = .true.
      green_split = .true.
    end if
    call deposit_tsc(n, x, y, z, am, h, gmin)
    call convolve()
    call gather_mesh(phi)
    call long_range_pair(0.0_dp, rs, rc, self, dself)
    call interpolate_shared(n, x, y, z, am, h, gmin, .false., gx, gy, gz, grpot, npout, -self)
    if (npout > 0) call off_grid_long(n, x, y, z, am, h, gmin, rs, rc, gx, gy, gz, grpot, &
         npout, verbose)
    call end_call(ngr, to_fixed, verbose)
  end subroutine qgrav_long

  !> The fine level of the two-level mesh of module gravity_short: on the box `fine` (xmin,
  !> xmax, ymin, ymax, zmin, zmax; the same NGRAV, plans and geometry rules as QGRAV), the band
  !> kernel phi_l(rs, rc) - phi_l(rs0, rc0) (long_range_pair: the fine and the coarse long-range
  !> parts) between the particles inside it (TSC, deconvolved, exact gradient, the self term
  !> taken out, as qgrav_long). inside(i): particle i is on this mesh; the others get zeros
  !> (their band pairs are summed directly). Collective; the outputs are identical on every rank.
  subroutine qgrav_band(n, x, y, z, am, fine, rs, rc, rs0, rc0, gx, gy, gz, grpot, inside)
    integer,  intent(in)  :: n
    real(dp), intent(in)  :: x(n), y(n), z(n), am(n), fine(6), rs, rc, rs0, rc0
    real(dp), intent(out) :: gx(n), gy(n), gz(n), grpot(n)
    logical,  intent(out) :: inside(n)
    real(dp) :: h(3), gmin(3), key(7), phif, phic, dphi, d(3)
    integer :: npout, ip, ijk(3)
    gx = 0.0_dp
    gy = 0.0_dp
    gz = 0.0_dp
    grpot = 0.0_dp
    inside = .false.
    if (n < 1) return
    call geometry([fine, 0.0_dp, 0.0_dp, 0.0_dp], h, gmin)
    key = [h, rs, rc, rs0, rc0]
    if (.not. allocated(gband)) allocate(gband(m, m, m))
    if (any(key /= band_key)) then
      call green_long_spectrum(h, rs, rc, gband, [rs0, rc0])
      band_key = key
    end if
    call deposit_tsc(n, x, y, z, am, h, gmin)
    call convolve(gband)
    call gather_mesh(phi)
    call long_range_pair(0.0_dp, rs, rc, phif, dphi)
    call long_range_pair(0.0_dp, rs0, rc0, phic, dphi)
    npout = 0
    call interpolate_shared(n, x, y, z, am, h, gmin, .false., gx, gy, gz, grpot, npout, &
         phic - phif)
    do ip = 1, n
      call locate3_tsc(x(ip), y(ip), z(ip), h, gmin, ijk, d, inside(ip))
    end do
  end subroutine qgrav_band

  !> The long-range pair potential of qgrav_long (per unit masses, G = 1) and d phi_l/dr:
  !>   phi_l = -erf(r/(2 rs))/r + A + B r^2  (r < rc),   -1/r  (r >= rc),
  !> A, B such that phi_l and its derivative are continuous at rc. The short-range pair of
  !> module gravity_short is then -1/r - phi_l: -erfc(r/(2 rs))/r shifted to zero potential
  !> and force at rc, and the two add up to -1/r exactly at every r (no truncation bias).
  !> r = 0 gives the limit -1/(sqrt(pi) rs) + A.
  elemental subroutine long_range_pair(r, rs, rc, phil, dphil)
    real(dp), intent(in)  :: r, rs, rc
    real(dp), intent(out) :: phil, dphil
    real(dp) :: aq, bq
    call split_shift(rs, rc, aq, bq)
    call long_range_shifted(r, rs, rc, aq, bq, phil, dphil)
  end subroutine long_range_pair

  !> A and B of long_range_pair for the split (rs, rc): the values of the shifted short-range
  !> pair -erfc(r/(2 rs))/r - A - B r^2 and of its derivative vanish at rc.
  elemental subroutine split_shift(rs, rc, aq, bq)
    real(dp), intent(in)  :: rs, rc
    real(dp), intent(out) :: aq, bq
    real(dp) :: xc, phis_c, dphis_c
    xc = rc / (2.0_dp * rs)
    phis_c = -erfc(xc) / rc
    dphis_c = erfc(xc) / rc**2 + exp(-xc * xc) / (sqrt(pi) * rs * rc)
    bq = dphis_c / (2.0_dp * rc)
    aq = phis_c - bq * rc**2
  end subroutine split_shift

  !> long_range_pair with A, B of split_shift given: for the loops that evaluate one split at
  !> many r (the spectrum, the band pairs, the particles off the mesh).
  elemental subroutine long_range_shifted(r, rs, rc, aq, bq, phil, dphil)
    real(dp), intent(in)  :: r, rs, rc, aq, bq
    real(dp), intent(out) :: phil, dphil
    real(dp) :: xr
    if (r >= rc) then
      phil = -1.0_dp / r
      dphil = 1.0_dp / (r * r)
      return
    end if
    if (r <= 0.0_dp) then
      phil = -1.0_dp / (sqrt(pi) * rs) + aq
      dphil = 0.0_dp
      return
    end if
    xr = r / (2.0_dp * rs)
    phil = -erf(xr) / r + aq + bq * r * r
    dphil = erf(xr) / (r * r) - exp(-xr * xr) / (sqrt(pi) * rs * r) + 2.0_dp * bq * r
  end subroutine long_range_shifted

  !> The long-range spectrum: the DCT-I of G = phi_l(r)/(4 pi) (long_range_pair) on the octant (as
  !> green_spectrum), divided by the square of the TSC window prod_d sinc^3(pi k_d/NNGRAV),
  !> scaled by 4 pi/NNGRAV^3. The filter exp(-k^2 rs^2) keeps the deconvolved spectrum
  !> bounded (rs >= 1 cell: at the Nyquist corner 1/W^2 ~ 10^7 meets e^-46).
  !> band present (rs0, rc0): the band kernel phi_l(rs, rc) - phi_l(rs0, rc0) of the fine level
  !> of the two-level mesh, into gspec.
  subroutine green_long_spectrum(h, rs, rc, gspec, band)
    real(dp), intent(in) :: h(3), rs, rc
    real(C_DOUBLE), intent(out) :: gspec(m, m, m)
    real(dp), intent(in), optional :: band(2)
    real(dp) :: dz2, dy2, dx, r, phil, dphil, phic, dphic, deconv(m), aq, bq, aq0, bq0
    integer :: a, b, c
    call split_shift(rs, rc, aq, bq)
    if (present(band)) call split_shift(band(1), band(2), aq0, bq0)
    do c = 1, m
      dz2 = (real(c - 1, dp) * h(3))**2
      do b = 1, m
        dy2 = (real(b - 1, dp) * h(2))**2
        do a = 1, m
          dx = real(a - 1, dp) * h(1)
          r = sqrt(dx * dx + dy2 + dz2)
          call long_range_shifted(r, rs, rc, aq, bq, phil, dphil)
          if (present(band)) then
            call long_range_shifted(r, band(1), band(2), aq0, bq0, phic, dphic)
            phil = phil - phic
          end if
          gspec(a, b, c) = phil / fourpi
        end do
      end do
    end do
    call dct1_3d(gspec)
    deconv(1) = 1.0_dp
    do a = 2, m
      r = pi * real(a - 1, dp) / real(nn, dp)
      deconv(a) = (r / sin(r))**6
    end do
    do c = 1, m
      do b = 1, m
        gspec(:, b, c) = gspec(:, b, c) * deconv(:) * (deconv(b) * deconv(c) * &
             (fourpi / real(nn, dp)**3))
      end do
    end do
  end subroutine green_long_spectrum

  !> TSC node and offset of one coordinate: node i = nint(xi) with its neighbours i-1, i+1,
  !> d = xi - i in [-1/2, 1/2); inside when 2 <= i <= NGRAV (the 27 nodes lie in 1..NGRAV+1).
  pure subroutine locate_tsc(c, cmin, h, i, d, inside)
    real(dp), intent(in)  :: c, cmin, h
    integer,  intent(out) :: i
    real(dp), intent(out) :: d
    logical,  intent(out) :: inside
    real(dp) :: xi
    xi = (c - cmin) / h + 1.0_dp
    inside = xi >= 1.5_dp .and. xi < real(ng, dp) + 0.5_dp
    if (inside) then
      i = int(xi + 0.5_dp)
      d = xi - real(i, dp)
    else
      i = 0
      d = 0.0_dp
    end if
  end subroutine locate_tsc

  pure subroutine locate3_tsc(xp, yp, zp, h, gmin, ijk, d, inside)
    real(dp), intent(in)  :: xp, yp, zp, h(3), gmin(3)
    integer,  intent(out) :: ijk(3)
    real(dp), intent(out) :: d(3)
    logical,  intent(out) :: inside
    logical :: ok(3)
    call locate_tsc(xp, gmin(1), h(1), ijk(1), d(1), ok(1))
    call locate_tsc(yp, gmin(2), h(2), ijk(2), d(2), ok(2))
    call locate_tsc(zp, gmin(3), h(3), ijk(3), d(3), ok(3))
    inside = all(ok)
  end subroutine locate3_tsc

  !> TSC weights of the nodes i-1, i, i+1 at offset d, and their derivatives in node units.
  pure subroutine tsc_weights(d, w, dw)
    real(dp), intent(in)  :: d
    real(dp), intent(out) :: w(-1:1), dw(-1:1)
    w = [0.5_dp * (0.5_dp - d)**2, 0.75_dp - d * d, 0.5_dp * (0.5_dp + d)**2]
    dw = [d - 0.5_dp, -2.0_dp * d, d + 0.5_dp]
  end subroutine tsc_weights

  !> TSC masses into the owned z-planes (all particles visited in order, as deposit).
  subroutine deposit_tsc(n, x, y, z, am, h, gmin)
    integer,  intent(in) :: n
    real(dp), intent(in) :: x(n), y(n), z(n), am(n), h(3), gmin(3)
    integer :: t
    ! threads: plane ranges, every particle visited in order (as deposit)
    !$omp parallel do schedule(static, 1)
    do t = 0, nthreads - 1
      call deposit_planes(plane_first(t), plane_first(t + 1) - 1)
    end do
    !$omp end parallel do
  contains
    subroutine deposit_planes(kla, klb)
      integer, intent(in) :: kla, klb
      integer :: ip, ijk(3), p, q, r, kl
      real(dp) :: d(3), wx(-1:1), wy(-1:1), wz(-1:1), dw(-1:1), wzm
      logical :: inside
      if (klb < kla) return
      rmesh(:, 1:m, kla:klb) = 0.0_dp
      do ip = 1, n
        call locate_tsc(z(ip), gmin(3), h(3), ijk(3), d(3), inside)
        if (.not. inside) cycle
        if (ijk(3) + 1 <= z0 + kla - 1 .or. ijk(3) - 1 > z0 + klb) cycle
        call locate_tsc(x(ip), gmin(1), h(1), ijk(1), d(1), inside)
        if (.not. inside) cycle
        call locate_tsc(y(ip), gmin(2), h(2), ijk(2), d(2), inside)
        if (.not. inside) cycle
        call tsc_weights(d(1), wx, dw)
        call tsc_weights(d(2), wy, dw)
        call tsc_weights(d(3), wz, dw)
        do r = -1, 1
          kl = ijk(3) + r - int(z0)
          if (kl < kla .or. kl > klb) cycle
          wzm = am(ip) * wz(r)
          do q = -1, 1
            do p = -1, 1
              rmesh(ijk(1) + p, ijk(2) + q, kl) = rmesh(ijk(1) + p, ijk(2) + q, kl) &
                   + wx(p) * wy(q) * wzm
            end do
          end do
        end do
      end do
    end subroutine deposit_planes
  end subroutine deposit_tsc

  !> TSC potential and its exact gradient at particles i1..i2 (the self term taken out).
  subroutine interpolate_long(n, x, y, z, am, h, gmin, self, gx, gy, gz, grpot, npout, i1, i2)
    integer,  intent(in)    :: n, i1, i2
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n), h(3), gmin(3)
    real(dp), intent(in)    :: self  !< -phi(0) of the mesh's kernel: the self term taken out
    real(dp), intent(inout) :: gx(n), gy(n), gz(n), grpot(n)
    integer,  intent(inout) :: npout
    integer :: ip, ijk(3), p, q, r, a, b, c
    real(dp) :: d(3), wx(-1:1), wy(-1:1), wz(-1:1), dwx(-1:1), dwy(-1:1), dwz(-1:1), &
         sp, sx, sy, sz, v
    logical :: inside
    !$omp parallel do schedule(static) private(ijk, p, q, r, a, b, c, d, wx, wy, wz, dwx, dwy, &
    !$omp dwz, sp, sx, sy, sz, v, inside) reduction(+:npout)
    do ip = i1, i2
      call locate3_tsc(x(ip), y(ip), z(ip), h, gmin, ijk, d, inside)
      if (.not. inside) then
        npout = npout + 1
        cycle
      end if
      call tsc_weights(d(1), wx, dwx)
      call tsc_weights(d(2), wy, dwy)
      call tsc_weights(d(3), wz, dwz)
      sp = 0; sx = 0; sy = 0; sz = 0
      do r = -1, 1
        c = ijk(3) + r
        do q = -1, 1
          b = ijk(2) + q
          do p = -1, 1
            a = ijk(1) + p
            v = phi(a, b, c)
            sp = sp + wx(p) * wy(q) * wz(r) * v
            sx = sx + dwx(p) * wy(q) * wz(r) * v
            sy = sy + wx(p) * dwy(q) * wz(r) * v
            sz = sz + wx(p) * wy(q) * dwz(r) * v
          end do
        end do
      end do
      grpot(ip) = sp + am(ip) * self
      gx(ip) = -sx / h(1)
      gy(ip) = -sy / h(2)
      gz(ip) = -sz / h(3)
    end do
    !$omp end parallel do
  end subroutine interpolate_long

  !> Off the mesh in qgrav_long: the inside mass M as a monopole at its centre of mass of the
  !> filtered potential (M phi_l(|r - R|) for each outside particle, the reaction on the inside
  !> ones, as off_grid), and phi_l between every two outside particles (summed in index order).
  subroutine off_grid_long(n, x, y, z, am, h, gmin, rs, rc, gx, gy, gz, grpot, npout, verbose)
    integer,  intent(in)    :: n, npout
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n), h(3), gmin(3), rs, rc
    real(dp), intent(inout) :: gx(n), gy(n), gz(n), grpot(n)
    logical,  intent(in)    :: verbose
    real(dp) :: amin, cm(3), d(3), r, phil, dphil, dpot, dg(3), f(3), aq, bq
    integer :: ip, jp, k, ijk(3)
    integer, allocatable :: outside(:)
    logical :: inside
    allocate(outside(npout))
    call split_shift(rs, rc, aq, bq)
    amin = 0.0_dp
    cm = 0.0_dp
    k = 0
    do ip = 1, n
      call locate3_tsc(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (inside) then
        amin = amin + am(ip)
        cm = cm + am(ip) * [x(ip), y(ip), z(ip)]
      else
        k = k + 1
        outside(k) = ip
      end if
    end do
    if (amin > 0.0_dp) cm = cm / amin
    if (verbose .and. grank == 0) then
      write(output_unit, '(a,i0,a,es14.6)') ' QGRAV: NPOUT= ', npout, '  AMIN= ', amin
      if (.not. told_off_mesh) write(output_unit, '(a)') ' QGRAV: particles off the mesh ' // &
           'feel the mesh mass as a monopole (long range) and each other exactly'
      flush(output_unit)
    end if
    told_off_mesh = .true.
    dpot = 0.0_dp
    dg = 0.0_dp
    do k = 1, npout
      ip = outside(k)
      grpot(ip) = 0.0_dp
      gx(ip) = 0.0_dp
      gy(ip) = 0.0_dp
      gz(ip) = 0.0_dp
      if (amin > 0.0_dp) then
        d = [x(ip), y(ip), z(ip)] - cm
        r = sqrt(d(1)**2 + d(2)**2 + d(3)**2)
        call long_range_shifted(r, rs, rc, aq, bq, phil, dphil)
        grpot(ip) = amin * phil
        if (r > 0.0_dp) then
          gx(ip) = -amin * dphil * d(1) / r
          gy(ip) = -amin * dphil * d(2) / r
          gz(ip) = -amin * dphil * d(3) / r
          dg = dg + am(ip) * dphil * d / r
        end if
        dpot = dpot + am(ip) * phil
      end if
    end do
    do k = 1, npout
      ip = outside(k)
      do jp = 1, npout
        if (jp == k) cycle
        d = [x(ip) - x(outside(jp)), y(ip) - y(outside(jp)), z(ip) - z(outside(jp))]
        r = sqrt(d(1)**2 + d(2)**2 + d(3)**2)
        call long_range_shifted(r, rs, rc, aq, bq, phil, dphil)
        grpot(ip) = grpot(ip) + am(outside(jp)) * phil
        if (r > 0.0_dp) then
          gx(ip) = gx(ip) - am(outside(jp)) * dphil * d(1) / r
          gy(ip) = gy(ip) - am(outside(jp)) * dphil * d(2) / r
          gz(ip) = gz(ip) - am(outside(jp)) * dphil * d(3) / r
        end if
      end do
    end do
    if (.not. (amin > 0.0_dp)) return
    do ip = 1, n
      call locate3_tsc(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (.not. inside) cycle
      grpot(ip) = grpot(ip) + dpot
      gx(ip) = gx(ip) + dg(1)
      gy(ip) = gy(ip) + dg(2)
      gz(ip) = gz(ip) + dg(3)
    end do
  end subroutine off_grid_long

  !> QGRAV2 (spec §7.1): everything QGRAV does (same box logic, outputs and mesh potential),
  !> plus the tidal tensor tid(:, i) = (g_xx, g_xy, g_xz, g_yy, g_yz, g_zz) at every
  !> particle, g_ab = -d2 Phi/dx_a dx_b (code sign: Phi < 0, g = -grad Phi).
  !> Mesh second differences, CIC-interpolated like GX; a stencil that would leave the
  !> gathered planes (node 1 of a dimension) gives 0 there, as for the forces (B2).
  !> Particles off the mesh: the point-mass tensor of the inside mass, with the reaction.
  !> Collective; the outputs are identical on every rank.
  subroutine qgrav2(n, x, y, z, am, ngr, box, t, gx, gy, gz, grpot, tid, npout, selfcorr, &
       verbose)
    integer,  intent(in)    :: n
    real(dp), intent(in)    :: x(n), y(n), z(n), am(n)
    integer,  intent(inout) :: ngr
    real(dp), intent(inout) :: box(9)
    real(dp), intent(in)    :: t
    real(dp), intent(out)   :: gx(n), gy(n), gz(n), grpot(n)
    real(dp), intent(out)   :: tid(6, n)
    integer,  intent(out)   :: npout
    logical,  intent(in)    :: selfcorr, verbose
    real(dp) :: h(3), gmin(3), f(3), wx(0:1), wy(0:1), wz(0:1), w, s(6), inv2h(3), &
         amin, cm(3), d(3), r2, r5, ext(6)
    integer :: ip, ijk(3), p, q, r, a, b, c
    logical :: inside

    call qgrav(n, x, y, z, am, ngr, box, t, gx, gy, gz, grpot, npout, selfcorr, verbose)
    tid = 0.0_dp
    if (n < 1) return
    ! qgrav left the box it used in `box` and the mesh potential in phi.
    call geometry(box, h, gmin)
    inv2h = 0.5_dp / h
    do ip = 1, n
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (.not. inside) cycle
      wx = [1.0_dp - f(1), f(1)]
      wy = [1.0_dp - f(2), f(2)]
      wz = [1.0_dp - f(3), f(3)]
      s = 0.0_dp
      do r = 0, 1
        c = ijk(3) + r
        do q = 0, 1
          b = ijk(2) + q
          do p = 0, 1
            a = ijk(1) + p
            w = wx(p) * wy(q) * wz(r)
            ! g_ab = d_b F_a: central differences of the mesh force F = -D Phi
            s(1) = s(1) + w * (fmesh(1, a + 1, b, c) - fmesh(1, a - 1, b, c))
            s(2) = s(2) + w * (fmesh(1, a, b + 1, c) - fmesh(1, a, b - 1, c))
            s(3) = s(3) + w * (fmesh(1, a, b, c + 1) - fmesh(1, a, b, c - 1))
            s(4) = s(4) + w * (fmesh(2, a, b + 1, c) - fmesh(2, a, b - 1, c))
            s(5) = s(5) + w * (fmesh(2, a, b, c + 1) - fmesh(2, a, b, c - 1))
            s(6) = s(6) + w * (fmesh(3, a, b, c + 1) - fmesh(3, a, b, c - 1))
          end do
        end do
      end do
      tid(:, ip) = s * [inv2h(1), inv2h(2), inv2h(3), inv2h(2), inv2h(3), inv2h(3)]
    end do
    if (npout < 1) return

    ! Off the mesh (§7.1): g_ab = M (3 D_a D_b - delta_ab r^2)/r^5, D = R_in - r_p.
    amin = 0.0_dp
    cm = 0.0_dp
    do ip = 1, n
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (.not. inside) cycle
      amin = amin + am(ip)
      cm = cm + am(ip) * [x(ip), y(ip), z(ip)]
    end do
    if (.not. (amin > 0.0_dp)) return
    cm = cm / amin
    ext = 0.0_dp
    do ip = 1, n
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (inside) cycle
      d = cm - [x(ip), y(ip), z(ip)]
      r2 = d(1)**2 + d(2)**2 + d(3)**2
      r5 = r2 * r2 * sqrt(r2)
      s = [3 * d(1) * d(1) - r2, 3 * d(1) * d(2), 3 * d(1) * d(3), &
           3 * d(2) * d(2) - r2, 3 * d(2) * d(3), 3 * d(3) * d(3) - r2] / r5
      tid(:, ip) = amin * s
      ext = ext + am(ip) * s
    end do
    do ip = 1, n
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (inside) tid(:, ip) = tid(:, ip) + ext
    end do

  contains

    !> Mesh force component k, F_k = -D_k Phi (central difference), at node (a, b, c); 0
    !> where its stencil leaves the gathered nodes 1..NGRAV+1 (node 1 as in §6.5, B2).
    pure real(dp) function fmesh(k, a, b, c)
      integer, intent(in) :: k, a, b, c
      integer :: e(3), lo(3), hi(3)
      fmesh = 0.0_dp
      e = 0
      e(k) = 1
      lo = [a, b, c] - e
      hi = [a, b, c] + e
      if (any(lo < 1) .or. any(hi > ng + 1)) return
      fmesh = (phi(lo(1), lo(2), lo(3)) - phi(hi(1), hi(2), hi(3))) * inv2h(k)
    end function fmesh

  end subroutine qgrav2

  !> QGRAVRAD (spec §7.3): the radiation-reaction potential R of BDS, lap R = +4 pi S with
  !> S = (Q3_ab x_b) d_a rho on the mesh (rho = CIC mass per node, x = absolute node
  !> coordinates), on the box and Green's spectrum of the preceding QGRAV/QGRAV2 call.
  !> Returns (dpx, dpy, dpz) = -grad R, CIC sums of central differences of R.
  !> Particles must be strictly inside (2 <= I, J, K <= NGRAV-1); others get 0 (spec).
  !> q3: (xx, xy, xz, yy, yz, zz). Sane B11: the 4 pi is part of the Green's spectrum,
  !> so every source node is scaled alike (the original missed row NGRAV+1 in x and y).
  !> Collective; the outputs are identical on every rank.
  subroutine qgravrad(n, x, y, z, am, box, q3, dpx, dpy, dpz)
    integer,  intent(in)  :: n
    real(dp), intent(in)  :: x(n), y(n), z(n), am(n)
    real(dp), intent(in)  :: box(9)
    real(dp), intent(in)  :: q3(6)
    real(dp), intent(out) :: dpx(n), dpy(n), dpz(n)
    real(dp) :: h(3), gmin(3), f(3), wx(0:1), wy(0:1), wz(0:1), inv2h(3), sp, sx, sy, sz, &
         xa, yb, zc, qx, qy, qz
    integer :: ip, ijk(3), p, q, r, a, b, c, kl
    logical :: inside

    if (.not. ready) call abort_run('QGRAVRAD: qgrav_setup was not called', 2)
    dpx = 0.0_dp
    dpy = 0.0_dp
    dpz = 0.0_dp
    if (n < 1) return
    call geometry(box, h, gmin)
    if (.not. green_ok .or. green_split .or. any(abs(h - hcache) > 0.0_dp)) &
         call green_spectrum(h)
    if (.not. allocated(rho1)) allocate(rho1(0:ng + 2, 0:ng + 2, 0:ng + 2))
    if (.not. allocated(rrad)) allocate(rrad(ng + 1, ng + 1, ng + 1))
    inv2h = 0.5_dp / h

    ! CIC masses of the strictly inside particles, on every rank (all particles, in order).
    rho1 = 0.0_dp
    do ip = 1, n
      call strict_cell(ip)
      if (.not. inside) cycle
      wx = [1.0_dp - f(1), f(1)]
      wy = [1.0_dp - f(2), f(2)]
      wz = [1.0_dp - f(3), f(3)]
      do r = 0, 1
        do q = 0, 1
          do p = 0, 1
            rho1(ijk(1) + p, ijk(2) + q, ijk(3) + r) = rho1(ijk(1) + p, ijk(2) + q, ijk(3) + r) &
                 + am(ip) * wx(p) * wy(q) * wz(r)
          end do
        end do
      end do
    end do

    ! Source S = (Q3 r)_a (rho(+e_a) - rho(-e_a))/(2 h_a) on the owned planes (nodes
    ! 1..NGRAV+1: rho lives on 2..NGRAV, so S does on 1..NGRAV+1, inside the zero padding).
    ! Rows y <= m of the owned planes, as in deposit (convolve zeroes the rows y > m).
    rmesh(:, 1:m, :) = 0.0_dp
    do kl = 1, int(local_nz)
      c = int(z0) + kl
      if (c > ng + 1) cycle
      zc = gmin(3) + real(c - 1, dp) * h(3)
      do b = 1, ng + 1
        yb = gmin(2) + real(b - 1, dp) * h(2)
        do a = 1, ng + 1
          xa = gmin(1) + real(a - 1, dp) * h(1)
          qx = q3(1) * xa + q3(2) * yb + q3(3) * zc
          qy = q3(2) * xa + q3(4) * yb + q3(5) * zc
          qz = q3(3) * xa + q3(5) * yb + q3(6) * zc
          rmesh(a, b, kl) = qx * (rho1(a + 1, b, c) - rho1(a - 1, b, c)) * inv2h(1) &
               + qy * (rho1(a, b + 1, c) - rho1(a, b - 1, c)) * inv2h(2) &
               + qz * (rho1(a, b, c + 1) - rho1(a, b, c - 1)) * inv2h(3)
        end do
      end do
    end do
    call convolve()
    call gather_mesh(rrad)

    do ip = 1, n
      call strict_cell(ip)
      if (.not. inside) cycle
      ! a strict cell has ijk >= 2: no difference is left out at a lower face
      call cic_sums(rrad, ijk, f, sp, sx, sy, sz)
      dpx(ip) = sx * inv2h(1)
      dpy(ip) = sy * inv2h(2)
      dpz(ip) = sz * inv2h(3)
    end do

  contains

    !> Cell of particle ip, inside only when 2 <= I, J, K <= NGRAV-1 (§7.3).
    subroutine strict_cell(ip)
      integer, intent(in) :: ip
      call locate3(x(ip), y(ip), z(ip), h, gmin, ijk, f, inside)
      if (inside) inside = all(ijk >= 2)
    end subroutine strict_cell

  end subroutine qgravrad

end module gravity_fft
