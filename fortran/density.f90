!> density: RHOS, the SPH density by gather-scatter over the neighbour lists (spec §4).
!>
!>   rho_i = sum_j m_j (W(r_ij, h_i) + W(r_ij, h_j)) / 2,   self term m_i W(0, h_i)
!>
!> computed as in the original: each owner i adds m_j W_ij(h_i)/2 to itself and
!> m_i W_ij(h_i)/2 to j (j in L(i) exactly when r_ij < 2 h_i), then the partial
!> sums are all-reduced. With a Wendland kernel (NKERNEL = 1, 2) the density then loses
!> the fraction eps(NNOPT) of its self term that Dehnen & Aly (2012, eq. 18) found the
!> kernels overestimate it by (kernel%self_bias_fraction). Then rho = max(rho, RHOTINY) and
!> POR2 = A rho^(GAM-2), or for NINTVAR = 2 (A holds u) P/rho^2 of module eos.
!> NGRADH = 1 hands NENE and the density to module gradh (the joint h-density solve).
!> Run-time parameters: GAM, NKERNEL, NNOPT, NGRADH.
module density
  use kinds, only: dp, pi
  use params, only: gam, rhotiny, nkernel, nnopt, ngradh, nintvar, neos
  use kernel, only: kernel_w, self_bias_fraction
  use state, only: npart, x, y, z, am, hp, a, rho, por2, molweight
  use parallel, only: n_lower, n_upper, sum_reduce, abort_run, repr_real
  use eos, only: thermal_factors
  use neighbours, only: nene, nbr_start, nbr_end, nbr_list, longest_list, list_scatter_windows, &
       reserve_records, reserve_owner_records
  use timing, only: timer_push, timer_pop, ph_nene, ph_rhos
  use gradh, only: gradh_nene_rhos
  use threads, only: nthreads, tlo, thi, wlo, whi, records, scatter_buffer, replay_records, &
       first_in_window, contested, adds_directly
  implicit none
  private
  public :: rhos, nene_rhos, pressure_factors


contains

  !> RHOS on the current lists.
  subroutine rhos()
    rho(1:npart) = 0
    call owner_sums()
    call finish_densities()
  end subroutine rhos

  !> NENE, then RHOS (the order of every iteration), timed as ph_nene and ph_rhos. Where NENE
  !> filters the Verlet-skin supersets, the density sums of each block of owners run right
  !> after its filter (block_densities), while its lists and positions are in cache, and
  !> take the squared separations the filter computed: the same bits as NENE then RHOS.
  subroutine nene_rhos(verbose)
    logical, intent(in) :: verbose
    logical :: fused
    if (ngradh == 1) then
      ! the variational formulation: h and rho solved together (module gradh)
      call gradh_nene_rhos(verbose)
      call timer_push(ph_rhos)
      call pressure_factors()
      call timer_pop()
      return
    end if
    call timer_push(ph_nene)
    rho(1:npart) = 0
    call nene(verbose, on_block=block_densities, fused=fused, threadsafe_hook=.true.)
    ! what the threads added outside their windows (module threads), in order
    if (fused) call replay_records(rho, npart)
    call timer_pop()
    call timer_push(ph_rhos)
    if (.not. fused) call owner_sums()
    call finish_densities()
    call timer_pop()
  end subroutine nene_rhos

  !> The sums of every owner's list, separations computed here: the owners in nthreads
  !> chunks, each adding inside its window (module threads), the rest replayed in order.
  subroutine owner_sums()
    integer :: t
    call list_scatter_windows()
    !$omp parallel do schedule(static, 1) private(t)
    do t = 0, nthreads - 1
      call chunk_sums(t)
    end do
    !$omp end parallel do
    call replay_records(rho, npart)
  contains
    subroutine chunk_sums(t)
      integer, intent(in) :: t
      real(dp), allocatable :: w(:), r2(:)
      integer :: i, ii, need
      need = longest_list()
      allocate(w(need), r2(need))
      records(t)%nrec = 0
      call reserve_records(t, 1, tlo(t) - n_lower + 1, thi(t) - n_lower + 1, nbr_list)
      do i = tlo(t), thi(t)
        ii = i - n_lower + 1
        call reserve_owner_records(t, ii)
        call owner_separations(i, nbr_start(ii), nbr_end(ii), nbr_list, x, y, z, r2)
        call owner_density(i, nbr_start(ii), nbr_end(ii), nbr_list, r2, am, hp, w, rho, &
             wlo(t), whi(t), records(t))
      end do
    end subroutine chunk_sums
  end subroutine owner_sums

  !> neighbours%list_block_hook: the sums of owner slots ii0..ii1, whose lists NENE has
  !> just filtered into list; r2(k - base) is the squared separation of list entry k. Thread t
  !> adds inside its window (module threads; NENE set the windows of its chunks), and the
  !> timer is left to the caller when the hook runs in threads.
  subroutine block_densities(ii0, ii1, base, list, r2, t)
    integer, intent(in) :: ii0, ii1, base, t
    integer, intent(inout) :: list(:)
    real(dp), intent(in) :: r2(:)
    real(dp), allocatable :: w(:)
    integer :: ii, wl, wh
    if (nthreads == 1) call timer_push(ph_rhos)
    wl = 1
    wh = npart
    if (nthreads > 1) then
      wl = wlo(t)
      wh = whi(t)
    end if
    allocate(w(maxval(nbr_end(ii0:ii1) - nbr_start(ii0:ii1)) + 1))
    call reserve_records(t, 1, ii0, ii1, list)
    do ii = ii0, ii1
      call owner_density(ii + n_lower - 1, nbr_start(ii), nbr_end(ii), list, &
           r2(nbr_start(ii) - base:), am, hp, w, rho, wl, wh, records(t))
    end do
    if (nthreads == 1) call timer_pop()
  end subroutine block_densities

  !> The all-reduce of the partial sums, the Wendland kernels' self-contribution correction,
  !> the floor RHOTINY and POR2 = A rho^(GAM-2).
  subroutine finish_densities()
    real(dp) :: self_bias
    call sum_reduce(rho(1:npart))
    if (nkernel /= 0) then
      ! eps m_i W(0, h_i): at most 6% of the self term (C6 at NNOPT = 48), so rho stays > 0
      self_bias = self_bias_fraction(nkernel, nnopt) * kernel_w(nkernel, 0.0_dp)
      rho(1:npart) = rho(1:npart) - self_bias * am(1:npart) / hp(1:npart)**3
    end if
    call pressure_factors()
  end subroutine finish_densities

  !> The floor RHOTINY and POR2 = A rho^(GAM-2) (NINTVAR = 2: P/rho^2 and c from module eos;
  !> a particle with u <= 0, or whose temperature cannot be found, stops the run naming it).
  subroutine pressure_factors()
    integer :: ibad
    character(len=16) :: num
    rho(1:npart) = max(rho(1:npart), rhotiny)
    if (nintvar == 2) then
      call thermal_factors(npart, rho, a, por2, ibad, molweight)
      if (ibad /= 0) then
        write(num, '(i0)') ibad
        call abort_run('EOS: particle '//trim(num)//' has u='//repr_real(a(ibad))//' rho='// &
             repr_real(rho(ibad))//': no temperature (u must be > 0; NEOS='// &
             trim(merge('1', '0', neos == 1))//')', 3)
      end if
    else if (gam == 2.0_dp) then
      ! rho^0 = 1 exactly: the same bits without N calls of pow (the n = 1 polytropes)
      por2(1:npart) = a(1:npart)
    else
      por2(1:npart) = a(1:npart) * rho(1:npart)**(gam - 2.0_dp)
    end if
  end subroutine pressure_factors

  !> r2(k) = |r_i - r_j|^2 for the entries j of list(k1:k2).
  subroutine owner_separations(i, k1, k2, list, px, py, pz, r2)
    integer, intent(in) :: i, k1, k2, list(*)
    real(dp), intent(in) :: px(*), py(*), pz(*)
    real(dp), intent(out) :: r2(*)
    integer :: j, k
    real(dp) :: dx, dy, dz, xi, yi, zi
    xi = px(i); yi = py(i); zi = pz(i)
    do k = 1, k2 - k1 + 1
      j = list(k1 + k - 1)
      dx = xi - px(j); dy = yi - py(j); dz = zi - pz(j)
      r2(k) = dx*dx + dy*dy + dz*dz
    end do
  end subroutine owner_separations

  !> The contributions of owner i's list (entries k1..k2 of list, squared separations
  !> r2(1:k2-k1+1)): m_j W_ij(h_i)/2 to rho_i, m_i W_ij(h_i)/2 to rho_j. Two passes: the kernel
  !> values first (a loop without stores to shared arrays, which the compiler vectorises),
  !> then the gather-scatter sums. The arrays are dummy arguments, so that the loops run
  !> in registers (the module's arrays are re-read through their descriptors after every
  !> store).
  subroutine owner_density(i, k1, k2, list, r2, pm, ph, w, dens, wl, wh, rec)
    integer, intent(in) :: i, k1, k2, list(*), wl, wh
    real(dp), intent(in) :: r2(*), pm(*), ph(*)
    real(dp), intent(inout) :: w(*), dens(*)
    !> j outside wl..wh: the contribution is recorded, in order (module threads)
    type(scatter_buffer), intent(inout) :: rec
    integer :: j, k, kw
    real(dp) :: hi2inv, hi3inv, rhoi, halfmi
    logical :: check
    hi2inv = 1.0_dp / (ph(i) * ph(i))
    hi3inv = hi2inv / ph(i)
    halfmi = 0.5_dp * pm(i)
    call kernel_w_block(nkernel, k2 - k1 + 1, r2, hi2inv, hi3inv, w)
    rhoi = 0
    ! the list is sorted by index and never reaches past wh (but with contested windows, where
    ! what lies beyond is contested): the entries below the window come first (recorded), the
    ! rest is added directly, without a branch unless some are contested
    kw = first_in_window(list(k1:k2), wl)
    do k = 1, kw - 1
      j = list(k1 + k - 1)
      rhoi = rhoi + 0.5_dp * pm(j) * w(k)
      rec%nrec = rec%nrec + 1
      rec%rec_j(rec%nrec) = j
      rec%rec_v(1, rec%nrec) = halfmi * w(k)
    end do
    check = rec%check_contested
    do k = kw, k2 - k1 + 1
      j = list(k1 + k - 1)
      rhoi = rhoi + 0.5_dp * pm(j) * w(k)
      ! (check is the same for the whole loop: the compiler takes it out, -funswitch-loops)
      if (check) then
        if (contested(j)) then
          rec%nrec = rec%nrec + 1
          rec%rec_j(rec%nrec) = j
          rec%rec_v(1, rec%nrec) = halfmi * w(k)
          cycle
        end if
      end if
      dens(j) = dens(j) + halfmi * w(k)
    end do
    if (adds_directly(i, wl, wh, rec)) then
      dens(i) = dens(i) + rhoi
    else
      rec%nrec = rec%nrec + 1
      rec%rec_j(rec%nrec) = i
      rec%rec_v(1, rec%nrec) = rhoi
    end if
  end subroutine owner_density

  include 'kernel_spline.inc'
  include 'kernel_wendland.inc'
  include 'kernel_blocks.inc'

end module density
