!> particle_order: the memory order of the particles (issue 15), chosen by PARTICLEORDER:
!>   0 = the order of the setup or the file (StarCrash 1.0's),
!>   1 = (default) the user's numbering while it is local (consecutive particles are mostly
!>       neighbours: a lattice setup), else a spatial order (slabs across the star, a Morton
!>       Z-order curve within each); chosen at the start of a run, every reorder_every (25)
!>       iterations and after each outNNN.sph (module driver), with the permutation hidden from
!>       every output.
!> Why: the pair loops gather the data of each particle's neighbours. Where neighbours in space
!> are near in memory, those gathers hit the cache; a Monte Carlo setup (1em, 2cm) or a remnant
!> whose stars have mixed puts them anywhere (1em at 97.7k: 1.67 times slower per iteration than
!> in the spatial order, README "Performance"), and a thread's owners then reach all over the
!> index range, so that the scatter windows of module threads cannot split the pair sums.
!> How: each star's particles (1..NLEFT and NLEFT+1..N, or all of them for a single star) stay
!> in their own block of slots, so every per-star loop (RELAX, CMADJ, BIOUT, the history of each
!> star) keeps working on index ranges. Within a block the particles are ranked by slabs 2 <h>
!> thick across the block's longest side, then by the Morton key of their position (order_keys),
!> ties broken by the user's number, so the order is a function of the positions and h alone,
!> never of the order before. The keys are sorted by a stable least-significant-digit radix sort
!> (four passes of 16 bits, O(N)).
!> Restarts stay bit-exact with 8-byte dumps: restart.aux keeps the order of the run that wrote
!> restart.sph (at any moment: NITCH, CHECKMIN, a signal) and the resumed run takes it over; a
!> run resumed from outNNN.sph makes its order from the dump's positions, as the run that wrote
!> the dump did right after writing it. Both then renew it at the same iterations.
!> The arrays of module state (and the per-particle values of modules eos and gradh that a
!> step may read before it recomputes them) are permuted; the neighbour lists are rebuilt by
!> the next NENE. state%user_of and state%slot_of map slots and the user's numbers.
!> Results: the same physics, with sums taken in another order where the particles are
!> reordered, so they move within round-off (the README says so); a local numbering (every
!> lattice star, the reference runs) is kept and gives the bits of PARTICLEORDER = 0, StarCrash
!> 1.0's order.
!> Run-time parameters: PARTICLEORDER (module params).
module particle_order
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  use kinds, only: dp, i8
  use params, only: particleorder, quiet
  use parallel, only: is_root
  use state, only: npart, nleft, reordered, user_of, slot_of, x, y, z, vx, vy, vz, ux, uy, uz, &
       am, hp, a, rho, por2, grpot, vxdot, vydot, vzdot, adot, gx, gy, gz, divv, curlv, uijmax, &
       freacx, freacy, freacz, alphaav, hprev, molweight, nn, slot_number
  use eos, only: csound, temperature
  use gradh, only: psi, dh_factor
  use neighbours, only: invalidate_lists
  implicit none
  private
  public :: order_particles

  !> the order is renewed when NIT is a multiple of this: particles move by less than a
  !> smoothing length in 25 steps (Courant), and the renewal (keys, sort, permutation and one
  !> fresh list build) costs about what one NENE build does
  integer, parameter, public :: reorder_every = 25

  !> the user's numbering is kept where at least this fraction of consecutive particles are
  !> neighbours (numbering_locality): the lattice stars (0.89-0.93) and the hy1_ngr2 collision to
  !> its end at t = 6 (0.47; there a Morton order is 5% faster per iteration) keep their order and
  !> their bits, the Monte Carlo stars (0.01-0.03: 1.67 times faster reordered) are reordered
  real(dp), parameter, public :: local_fraction = 0.4_dp
  integer, parameter :: morton_bits = 17          !< Morton grid cells per axis: 2^17
  integer, parameter :: max_slabs = 1024          !< slabs: the key's top 10 bits
  integer, parameter :: digit_bits = 16, ndigit = 4   !< radix sort: 4 x 16 bits >= 10 + 3 x 17

contains

  !> Renew the memory order (PARTICLEORDER = 1; nothing for 0): the user's numbering where it is
  !> local (numbering_locality), else the spatial order of the positions; or `saved` (slot ->
  !> user, the order restart.aux kept) where it is one that this module could have made (a
  !> permutation that keeps each star's block). Collective in effect: every rank holds the same
  !> positions and computes the same permutation, with no communication.
  subroutine order_particles(saved)
    integer, intent(in), optional :: saved(:)
    integer, allocatable :: perm(:), users(:)
    integer :: s
    logical :: use_saved
    real(dp) :: f
    if (particleorder /= 1 .or. npart < 2) return
    use_saved = .false.
    if (present(saved)) use_saved = keeps_blocks(saved)
    if (.not. use_saved) then
      f = numbering_locality()
      if (f >= local_fraction) then
        ! the user's own order: nothing is permuted (the bits of PARTICLEORDER = 0)
        if (reordered) then
          call invalidate_lists()
          perm = slot_of
          call permute_state(perm)
          call clear_numbering()
        end if
        return
      end if
    end if
    ! the lists name the slots: they go first (and with them most of the memory they hold, so
    ! that the keys and the permutation never set the peak)
    call invalidate_lists()
    allocate(users(npart))
    if (use_saved) then
      users = saved
    else
      call spatial_order(users)
      if (.not. reordered .and. is_root() .and. .not. quiet) write(*, '(a,f5.1,a)') &
           ' ORDER: the particles go in spatial order in memory (of consecutive particle '// &
           'numbers', 100 * f, '% are neighbours); every output keeps their numbers'
    end if
    ! perm(new slot) = old slot of the particle that goes there
    if (reordered) then
      perm = slot_of(users)
    else
      perm = users
    end if
    if (.not. all(perm == [(s, s = 1, npart)])) call permute_state(perm)
    deallocate(perm)
    if (all(users == [(s, s = 1, npart)])) then
      call clear_numbering()
    else
      call set_numbering(users)
    end if
  end subroutine order_particles

  !> The fraction of the particles k = 1..N-1 whose successor k+1 in the user's numbering (the
  !> same star) lies within 2 h_k: 0.89-0.93 for the lattice stars of 1es and 2cr, 0.01-0.03 for
  !> the Monte Carlo 1em, 0.81 for the hy1_ngr2 collision at t = 3 and 0.47 at t = 6. A function of
  !> the positions and h only, so a resumed run decides as the run that wrote its dump.
  real(dp) function numbering_locality() result(f)
    integer :: k, s1, s2, nnear, npairs
    nnear = 0
    npairs = 0
    do k = 1, npart - 1
      if (k == nleft .and. nleft < npart) cycle
      s1 = slot_number(k); s2 = slot_number(k + 1)
      npairs = npairs + 1
      if ((x(s1) - x(s2))**2 + (y(s1) - y(s2))**2 + (z(s1) - z(s2))**2 < 4 * hp(s1)**2) &
           nnear = nnear + 1
    end do
    f = real(nnear, dp) / real(max(npairs, 1), dp)
  end function numbering_locality

  !> users: the spatial order (order_keys), star by star.
  subroutine spatial_order(users)
    integer, intent(out) :: users(:)
    if (nleft >= 1 .and. nleft < npart) then
      call order_block(1, nleft, users)
      call order_block(nleft + 1, npart, users)
    else
      call order_block(1, npart, users)
    end if
  end subroutine spatial_order

  !> Whether `order` (slot -> user) is a permutation of 1..N that keeps the users 1..NLEFT of a
  !> binary in slots 1..NLEFT.
  logical function keeps_blocks(order) result(ok)
    integer, intent(in) :: order(:)
    logical, allocatable :: seen(:)
    integer :: s, k
    ok = .false.
    if (size(order) /= npart) return
    allocate(seen(npart))
    seen = .false.
    do s = 1, npart
      k = order(s)
      if (k < 1 .or. k > npart) return
      if (seen(k)) return
      seen(k) = .true.
      if (nleft >= 1 .and. nleft < npart .and. ((s <= nleft) .neqv. (k <= nleft))) return
    end do
    ok = .true.
  end function keeps_blocks

  !> users(i1:i2): the users i1..i2 (one star) in the spatial order of their positions.
  subroutine order_block(i1, i2, users)
    integer, intent(in) :: i1, i2
    integer, intent(inout) :: users(:)
    integer :: m, k, s
    real(dp), allocatable :: px(:), py(:), pz(:), ph(:)
    integer(i8), allocatable :: keys(:)
    integer, allocatable :: idx(:)
    m = i2 - i1 + 1
    allocate(px(m), py(m), pz(m), ph(m))
    do k = 1, m
      s = slot_number(i1 - 1 + k)
      px(k) = x(s); py(k) = y(s); pz(k) = z(s); ph(k) = hp(s)
    end do
    keys = order_keys(px, py, pz, ph)
    idx = [(k, k = 1, m)]
    call radix_sort(keys, idx)
    users(i1:i2) = i1 - 1 + idx
  end subroutine order_block

  !> The sort keys of points with smoothing lengths ph: slabs across the longest side of their
  !> bounding box, 2 <h> thick (at most max_slabs of them), first, so that the contiguous index
  !> ranges of the threads (module threads) meet their neighbours' ranges only in one slab and
  !> their scatter windows keep most pair sums (a pure Morton order puts the particles next to
  !> the plane between two halves all over the second half's indices); then the Morton key on a
  !> 2^17 grid over the bounding cube (interleaved bits x, y, z from the top), so that neighbours
  !> within a slab are near in memory. A non-finite coordinate counts as the lower corner.
  function order_keys(px, py, pz, ph) result(keys)
    real(dp), intent(in) :: px(:), py(:), pz(:), ph(:)
    integer(i8), allocatable :: keys(:)
    real(dp) :: lo(3), hi(3), span, scale, thick
    integer(i8) :: c(3), slab
    integer :: k, b, d, axis
    real(dp) :: p(3)
    allocate(keys(size(px)))
    lo = [minval(px, mask=ieee_is_finite(px)), minval(py, mask=ieee_is_finite(py)), &
         minval(pz, mask=ieee_is_finite(pz))]
    hi = [maxval(px, mask=ieee_is_finite(px)), maxval(py, mask=ieee_is_finite(py)), &
         maxval(pz, mask=ieee_is_finite(pz))]
    axis = maxloc(hi - lo, dim=1)
    span = hi(axis) - lo(axis)
    scale = 0
    thick = 0
    if (span > 0 .and. ieee_is_finite(span)) then
      scale = (2.0_dp**morton_bits - 1) / span
      thick = max(2 * sum(ph, mask=ieee_is_finite(ph)) / size(ph), span / max_slabs)
    end if
    do k = 1, size(px)
      p = [px(k), py(k), pz(k)]
      do d = 1, 3
        if (ieee_is_finite(p(d))) then
          c(d) = min(int((p(d) - lo(d)) * scale, i8), 2_i8**morton_bits - 1)
        else
          c(d) = 0
        end if
      end do
      slab = 0
      if (thick > 0 .and. ieee_is_finite(p(axis))) &
           slab = min(int((p(axis) - lo(axis)) / thick, i8), int(max_slabs - 1, i8))
      keys(k) = slab
      do b = morton_bits - 1, 0, -1
        do d = 1, 3
          keys(k) = ior(ishft(keys(k), 1), iand(ishft(c(d), -b), 1_i8))
        end do
      end do
    end do
  end function order_keys

  !> Sort idx by keys (non-negative), stably: least-significant digit first, 16 bits a pass.
  subroutine radix_sort(keys, idx)
    integer(i8), intent(inout) :: keys(:)
    integer, intent(inout) :: idx(:)
    integer(i8), allocatable :: ktmp(:)
    integer, allocatable :: itmp(:), counts(:)
    integer :: pass, k, dgt, m, total, c
    m = size(keys)
    allocate(ktmp(m), itmp(m), counts(0:2**digit_bits))
    do pass = 0, ndigit - 1
      counts = 0
      do k = 1, m
        dgt = int(iand(ishft(keys(k), -digit_bits * pass), 2_i8**digit_bits - 1))
        counts(dgt + 1) = counts(dgt + 1) + 1
      end do
      if (maxval(counts) == m) cycle   ! one digit value for all: the pass moves nothing
      total = 0
      do dgt = 0, 2**digit_bits - 1
        c = counts(dgt + 1)
        counts(dgt) = total
        total = total + c
      end do
      do k = 1, m
        dgt = int(iand(ishft(keys(k), -digit_bits * pass), 2_i8**digit_bits - 1))
        counts(dgt) = counts(dgt) + 1
        ktmp(counts(dgt)) = keys(k)
        itmp(counts(dgt)) = idx(k)
      end do
      keys = ktmp
      idx = itmp
    end do
  end subroutine radix_sort

  !> Every per-particle array that a step may read before recomputing it: new(i) = old(perm(i)).
  subroutine permute_state(perm)
    integer, intent(in) :: perm(:)
    call permute(x); call permute(y); call permute(z)
    call permute(vx); call permute(vy); call permute(vz)
    call permute(ux); call permute(uy); call permute(uz)
    call permute(am); call permute(hp); call permute(a); call permute(rho)
    call permute(por2); call permute(grpot)
    call permute(vxdot); call permute(vydot); call permute(vzdot); call permute(adot)
    call permute(gx); call permute(gy); call permute(gz)
    call permute(divv); call permute(curlv); call permute(uijmax)
    call permute(freacx); call permute(freacy); call permute(freacz)
    call permute(alphaav); call permute(hprev); call permute(molweight)
    call permute(csound); call permute(temperature); call permute(psi); call permute(dh_factor)
    if (allocated(nn)) then
      if (size(nn) >= npart) nn(1:npart) = nn(perm)
    end if
  contains
    subroutine permute(v)
      real(dp), allocatable, intent(inout) :: v(:)
      if (.not. allocated(v)) return
      if (size(v) < npart) return
      v(1:npart) = v(perm)
    end subroutine permute
  end subroutine permute_state

  !> state%user_of = users (slot -> user) and its inverse slot_of.
  subroutine set_numbering(users)
    integer, intent(in) :: users(:)
    integer :: s
    if (allocated(user_of)) deallocate(user_of, slot_of)
    allocate(user_of(npart), slot_of(npart))
    user_of = users
    do s = 1, npart
      slot_of(users(s)) = s
    end do
    reordered = .true.
  end subroutine set_numbering

  !> Slot = the user's number again (no maps).
  subroutine clear_numbering()
    if (allocated(user_of)) deallocate(user_of, slot_of)
    reordered = .false.
  end subroutine clear_numbering

end module particle_order
