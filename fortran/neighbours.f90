!> neighbours: neighbour lists by a cell search (NENE) and the smoothing-length
!> update (ADJUST), spec §3.
!>
!> NENE: particles are binned into cubic cells of side HH = 0.65 <h> (half of spec §3.1's)
!> over the particle extent and sorted by cell (a counting sort with copies of
!> their coordinates, so the search streams through memory instead of following
!> the original's linked lists); each owner particle i of this rank gets the list of
!> all j (i itself included) with |r_i - r_j|^2 < 4 h_i^2. Lists hold indices
!> only, in compressed rows (nbr_start/nbr_list), so memory is ~4 bytes per actual
!> neighbour; the separations are recomputed by the pair loops (no stored XIJ/YIJ/ZIJ).
!> NNMAX (spec §3.1 step 5): the original stopped a list at NNMAX entries and
!> silently dropped the rest, which changes the physics (densities, forces, the
!> momentum balance). Here a list is never cut: it grows as far as needed, a
!> warning naming the number of particles above NNMAX and the largest list is
!> printed once per run, and NNMAX becomes a memory guard only: a list longer than
!> 10*NNMAX stops the run with a message giving the NNMAX that would allow it.
!> The cell grid always covers every particle: where the extent would need more
!> than max(8N, 4096) cells, HH is enlarged instead of dropping particles (the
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
  use parallel, only: n_lower, n_upper, sum_reduce_int, is_root, stop_run
  implicit none
  private

  integer, allocatable, public :: nbr_start(:)   !< row starts, owner slot ii = i - n_lower + 1
  integer, allocatable, public :: nbr_list(:)    !< neighbour indices (global)
  integer, public :: nex = 0                     !< particles with more than NNMAX neighbours (last NENE)
  integer, public :: nnbig = 0                   !< the longest list of the last NENE
  !> a list longer than guard_factor*NNMAX stops the run (memory guard)
  integer, parameter, public :: guard_factor = 10
  logical :: warned = .false.                    !< the NNMAX warning was printed in this run

  ! particles sorted by cell (counting sort): cell c holds sorted slots cstart(c)..cstart(c+1)-1,
  ! with their indices in sidx and their coordinates copied to sx, sy, sz, so that the
  ! candidate loop streams through contiguous memory (a linked list chases one cache miss
  ! per candidate)
  integer, allocatable :: cstart(:), cfill(:), sidx(:)
  real(dp), allocatable :: sx(:), sy(:), sz(:)

  public :: nene, adjust, neighbour_stats, reset_neighbour_warning

contains

  !> A new run: the NNMAX warning may be printed again (once).
  subroutine reset_neighbour_warning()
    warned = .false.
  end subroutine reset_neighbour_warning

  !> NENE: build the neighbour lists of this rank's owner particles; NN on all ranks.
  !> h_passes = .true. for the OPTHP smoothing-length passes of a setup: the first guesses
  !> may give huge lists that ADJUST shrinks at once, so the memory guard only counts there.
  subroutine nene(verbose, h_passes)
    logical, intent(in), optional :: verbose, h_passes
    real(dp) :: xmin, xmax, ymin, ymax, zmin, zmax, hh, hbar, r2, h2, xi, yi, zi, dx, dy, dz
    integer :: ncx, ncy, ncz, i, l, m, icell, ii, nlocal, cnt, pos, js, jrow, jlast
    integer :: k1, k2, l1, l2, m1, m2, kk1, kk2, cap, guard
    real(dp) :: dyb, dzb, rem, chord
    integer(i8) :: ncells
    character(len=400) :: msg

    nlocal = max(0, n_upper - n_lower + 1)
    xmin = minval(x(1:npart)); xmax = maxval(x(1:npart))
    ymin = minval(y(1:npart)); ymax = maxval(y(1:npart))
    zmin = minval(z(1:npart)); zmax = maxval(z(1:npart))
    hbar = sum(hp(1:npart)) / real(npart, dp)
    ! half the original's cell side 1.3 <h>: with rows cut to the 2h sphere the search then
    ! tests about 2 candidates per neighbour instead of 6 (the lists are the same sets)
    hh = 0.65_dp * hbar
    if (.not. (ieee_is_finite(xmax - xmin) .and. ieee_is_finite(ymax - ymin) .and. &
         ieee_is_finite(zmax - zmin) .and. ieee_is_finite(hh) .and. hh > 0)) then
      ! a NaN/Inf position or h (never from a validated dump; the driver checks every
      ! step): stop cleanly instead of computing cell indices from it
      call stop_run('NENE: non-finite particle positions or smoothing lengths '// &
           '(or all h = 0); cannot build the neighbour lists', 3)
    end if
    do
      ! cell counts in real arithmetic first, so that a huge extent cannot overflow INT
      if ((xmax - xmin) / hh + 1 <= 1.0e6_dp .and. (ymax - ymin) / hh + 1 <= 1.0e6_dp .and. &
           (zmax - zmin) / hh + 1 <= 1.0e6_dp) then
        ncx = int((xmax - xmin) / hh) + 1
        ncy = int((ymax - ymin) / hh) + 1
        ncz = int((zmax - zmin) / hh) + 1
        ncells = int(ncx, i8) * int(ncy, i8) * int(ncz, i8)
        if (ncells <= max(8_i8 * int(npart, i8), 4096_i8)) exit
      end if
      hh = hh * 1.25_dp
    end do

    if (allocated(cstart)) then
      if (size(cstart) < ncells + 1) deallocate(cstart, cfill)
    end if
    if (.not. allocated(cstart)) allocate(cstart(ncells + 1), cfill(ncells))
    if (allocated(sidx)) then
      if (size(sidx) < npart) deallocate(sidx, sx, sy, sz)
    end if
    if (.not. allocated(sidx)) allocate(sidx(npart), sx(npart), sy(npart), sz(npart))
    ! counting sort by cell; within a cell the particles are in decreasing index, the
    ! order in which the original walked its cell lists (spec §3.1)
    cfill(1:ncells) = 0
    do i = 1, npart
      icell = cell_of(i)
      cfill(icell) = cfill(icell) + 1
    end do
    cstart(1) = 1
    do icell = 1, int(ncells)
      cstart(icell + 1) = cstart(icell) + cfill(icell)
    end do
    cfill(1:ncells) = cstart(1:ncells)
    do i = npart, 1, -1
      icell = cell_of(i)
      js = cfill(icell)
      cfill(icell) = js + 1
      sidx(js) = i
      sx(js) = x(i); sy(js) = y(i); sz(js) = z(i)
    end do

    if (allocated(nbr_start)) then
      if (size(nbr_start) /= nlocal + 1) deallocate(nbr_start)
    end if
    if (.not. allocated(nbr_start)) allocate(nbr_start(nlocal + 1))
    if (.not. allocated(nbr_list)) allocate(nbr_list(max(1, nlocal) * min(nnmax, 2 * nnopt + 16)))

    nn(1:npart) = 0
    nex = 0
    pos = 0
    ! past the guard a list is only counted, not stored, so memory stays bounded
    ! and the message can give the exact count
    guard = guard_factor * nnmax
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      nbr_start(ii) = pos + 1
      xi = x(i); yi = y(i); zi = z(i)
      h2 = 4.0_dp * hp(i) * hp(i)
      k1 = max(1, int((xi - 2*hp(i) - xmin) / hh) + 1); k2 = min(ncx, int((xi + 2*hp(i) - xmin) / hh) + 1)
      l1 = max(1, int((yi - 2*hp(i) - ymin) / hh) + 1); l2 = min(ncy, int((yi + 2*hp(i) - ymin) / hh) + 1)
      m1 = max(1, int((zi - 2*hp(i) - zmin) / hh) + 1); m2 = min(ncz, int((zi + 2*hp(i) - zmin) / hh) + 1)
      cnt = 0
      ! cells k1..k2 of one (l, m) row are consecutive, so their particles are one
      ! contiguous run of sorted slots; rows that the 2h sphere cannot reach are skipped
      ! and each row is cut to the sphere's chord (kk1..kk2), so few candidates fail
      do m = m1, m2
        dzb = band_gap(zi, zmin, m)
        do l = l1, l2
          dyb = band_gap(yi, ymin, l)
          rem = h2 - dyb*dyb - dzb*dzb
          if (rem <= 0) cycle
          chord = sqrt(rem) * (1 + 1.0e-12_dp)
          kk1 = max(k1, int((xi - chord - xmin) / hh) + 1)
          kk2 = min(k2, int((xi + chord - xmin) / hh) + 1)
          if (kk2 < kk1) cycle
          jrow = kk1 + ncx * ((l - 1) + ncy * (m - 1))
          jlast = cstart(jrow + (kk2 - kk1) + 1) - 1
          do js = cstart(jrow), jlast
            dx = xi - sx(js); dy = yi - sy(js); dz = zi - sz(js)
            r2 = dx*dx + dy*dy + dz*dz
            if (r2 < h2) then
              cnt = cnt + 1
              if (cnt <= guard) then
                if (pos + cnt > size(nbr_list)) call grow(pos + cnt)
                nbr_list(pos + cnt) = sidx(js)
              end if
            end if
          end do
        end do
      end do
      pos = pos + min(cnt, guard)
      nn(i) = cnt
    end do
    nbr_start(nlocal + 1) = pos + 1
    call sum_reduce_int(nn(1:npart))
    ! NN is now the same on every rank, so every rank takes the same decisions
    nex = count(nn(1:npart) > nnmax)
    nnbig = maxval(nn(1:npart))
    if (nnbig > guard .and. .not. present_true(h_passes)) then
      write(msg, '(a,i0,a,i0,a,i0,a,i0,a,i0,a,i0,a)') 'NENE: ', nex, &
           ' particles have more than NNMAX=', nnmax, ' neighbours and the largest list (', &
           nnbig, ') exceeds the memory guard ', guard_factor, '*NNMAX=', guard, &
           '; set NNMAX >= ', (nnbig + guard_factor - 1) / guard_factor, &
           ' to allow it (or check HMIN/HMAX and the smoothing lengths)'
      call stop_run(msg, 3)
    end if
    if (nex > 0 .and. .not. warned .and. .not. present_true(h_passes)) then
      warned = .true.
      if (is_root()) then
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
    logical function present_true(flag)
      logical, intent(in), optional :: flag
      present_true = .false.
      if (present(flag)) present_true = flag
    end function present_true

    !> Distance from coordinate v to the band of cell c along one axis (0 inside), less a
    !> round-off margin so that a particle binned into the cell is never judged out of reach.
    real(dp) function band_gap(v, vmin, c)
      real(dp), intent(in) :: v, vmin
      integer, intent(in) :: c
      band_gap = max(0.0_dp, vmin + (c - 1) * hh - v, v - (vmin + c * hh)) - 1.0e-12_dp * hh
      band_gap = max(0.0_dp, band_gap)
    end function band_gap

    !> The cell of particle i (clamped: the particle at the maximum lands in the last cell).
    integer function cell_of(ip)
      integer, intent(in) :: ip
      integer :: kc, lc, mc
      kc = min(int((x(ip) - xmin) / hh) + 1, ncx)
      lc = min(int((y(ip) - ymin) / hh) + 1, ncy)
      mc = min(int((z(ip) - zmin) / hh) + 1, ncz)
      cell_of = kc + ncx * ((lc - 1) + ncy * (mc - 1))
    end function cell_of

    !> Enlarge nbr_list to hold at least `need` entries, keeping the first need-1.
    subroutine grow(need)
      integer, intent(in) :: need
      integer, allocatable :: tmp(:)
      cap = max(need, 2 * size(nbr_list))
      allocate(tmp(cap))
      tmp(1:need-1) = nbr_list(1:need-1)
      call move_alloc(tmp, nbr_list)
    end subroutine grow
  end subroutine nene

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
    integer :: i, nlow, nhigh
    real(dp), parameter :: third = 1.0_dp / 3.0_dp
    do i = 1, npart
      if (nn(i) /= 0) hp(i) = hp(i) * 0.5_dp * (1.0_dp + (real(nnopt, dp) / nn(i))**third)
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
