!> gravity_short: the self-gravity of NGRADH = 1, softened by the SPH kernel and consistent
!> with the particles (README "Gravity of NGRADH = 1"; Price & Monaghan 2007; the mesh/pair
!> split of Hockney & Eastwood 1988 and Springel 2005, sect. 3).
!>
!> The potential energy is that of the kernel mass distributions (j /= i):
!>   W = (1/2) sum_i sum_j m_i m_j phibar_ij,  phibar_ij = (phi(r_ij, h_i) + phi(r_ij, h_j))/2,
!>   phi(r, h) = Phi(r/h)/h, Phi(q) = -M(q)/q - 4 pi int_q^2 w(s) s ds,  M(q) = 4 pi int_0^q w s^2 ds,
!> (phi = -1/r beyond 2h), with w the run's kernel (NKERNEL). It is split exactly as
!>   -1/r = phi_l(r) + phi_s(r),  phi_l = -erf(r/(2 rs))/r (the mesh, gravity_fft%qgrav_long),
!>   phi_s = -erfc(r/(2 rs))/r, summed over the pairs r < r_cut = cut_in_rs rs (shifted by its
!>   value at r_cut, so that the pair potential is continuous),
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
!> Phi and Phi' are tabulated at startup on nt intervals of q by Gauss-Legendre quadrature and
!> interpolated as one cubic Hermite polynomial per interval; the force is the derivative of
!> that polynomial, so potential and force agree to round-off.
!> Parallel: the owners' pair sums (scatter for the list terms, gather for the phi_s pairs in
!> index order of a fixed cell grid) into one buffer, one sum over the ranks.
!> Run-time parameters: NGRADH (= 1 selects this module), NKERNEL, NGRAV and the box variables
!> (through qgrav_long). Constants: rs_cells, cut_in_rs, nt.
module gravity_short
  use kinds, only: dp, pi
  use params, only: nkernel, ngr, quiet
  use state, only: npart, t, x, y, z, am, hp, gx, gy, gz, grpot
  use parallel, only: n_lower, n_upper, sum_reduce, abort_run
  use neighbours, only: nbr_start, nbr_end, nbr_list, longest_list
  use gradh, only: dh_factor
  use gravity_fft, only: qgrav_long
  use kernel, only: kernel_w
  implicit none
  private

  !> the split scale in mesh cells (GADGET's ASMTH = 1.25: the TSC mesh force follows the
  !> filtered one to ~1e-3 beyond r ~ 2 rs)
  real(dp), public :: rs_cells = 1.25_dp
  !> the pair cut in units of rs: erfc(2.5) = 4.1e-4 of the Newtonian pair potential at r_cut
  real(dp), public :: cut_in_rs = 5.0_dp
  integer, parameter :: nt = 4096        !< table intervals on 0 <= q <= 2
  !> the largest cell grid of the pair search per dimension (far ejecta make cells larger)
  integer, parameter :: max_cells = 128

  real(dp), public :: zeta_on = 1
  real(dp), public :: rs_last = 0        !< the split scale of the last call
  integer :: table_kernel = -1           !< NKERNEL of the tables
  real(dp) :: ptab(0:nt), dptab(0:nt)    !< Phi(q_k), Phi'(q_k), q_k = 2k/nt
  real(dp), allocatable :: zeta(:), sums(:), bx(:), by(:), bz(:), bw(:)
  integer, allocatable :: cell_start(:), cell_order(:), cell_of(:)

  public :: kernel_softened_gravity, softened_pair, softened_table

contains

  !> Self-gravity of NGRADH = 1 into GX, GY, GZ, GRPOT (every rank the same values) for the box
  !> `box` of module forces (updated for NGR > 1); npout: particles off the mesh. Needs the
  !> grad-h lists and dh_factor of this step (module gradh). Collective.
  subroutine kernel_softened_gravity(box, npout)
    real(dp), intent(inout) :: box(9)
    integer,  intent(out)   :: npout
    integer :: n
    n = npart
    call ensure_tables()
    call ensure_work(n)
    call qgrav_long(n, x(1:n), y(1:n), z(1:n), am(1:n), ngr, box, t, rs_cells, gx(1:n), &
         gy(1:n), gz(1:n), grpot(1:n), npout, rs_last, .not. quiet)
    call owner_zeta(n)
    sums(1:7*n) = 0
    call list_terms(n)
    call short_range_pairs(n, rs_last, cut_in_rs * rs_last)
    call sum_reduce(sums(1:7*n))
    gx(1:n) = gx(1:n) + sums(1:n) / am(1:n) + sums(4*n+1:5*n)
    gy(1:n) = gy(1:n) + sums(n+1:2*n) / am(1:n) + sums(5*n+1:6*n)
    gz(1:n) = gz(1:n) + sums(2*n+1:3*n) / am(1:n) + sums(6*n+1:7*n)
    grpot(1:n) = grpot(1:n) + sums(3*n+1:4*n)
  end subroutine kernel_softened_gravity

  !> zeta_i of the owners (gather over their lists), then on every rank (exact sum of zeros).
  subroutine owner_zeta(n)
    integer, intent(in) :: n
    integer :: i, ii, k, j
    real(dp) :: hi, r, q, p, dp_, s
    zeta(1:n) = 0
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
    call sum_reduce(zeta(1:n))
  end subroutine owner_zeta

  !> The terms of the grad-h lists: dphi (potential and force) and the grad-h term, as momenta
  !> into sums(1:3n) and potentials into sums(3n+1:4n) (owner and neighbour, header).
  subroutine list_terms(n)
    integer, intent(in) :: n
    integer :: i, ii, k, j, m, k1
    real(dp) :: hi, hi2inv, hi5inv, ci, r2, r, q, p, dp_, dphi, ddphi, gij, mi, ax, ay, az, pot
    call ensure_list_buffers()
    do i = n_lower, n_upper
      ii = i - n_lower + 1
      k1 = nbr_start(ii)
      m = nbr_end(ii) - k1 + 1
      if (m < 1) cycle
      hi = hp(i)
      mi = am(i)
      hi2inv = 1.0_dp / (hi * hi)
      hi5inv = hi2inv * hi2inv / hi
      ci = 0.5_dp * mi * zeta(i) * dh_factor(i) * zeta_on
      do k = 1, m
        j = nbr_list(k1 + k - 1)
        bx(k) = x(i) - x(j)
        by(k) = y(i) - y(j)
        bz(k) = z(i) - z(j)
        bw(k) = bx(k)**2 + by(k)**2 + bz(k)**2
      end do
      call kernel_dw_block(nkernel, m, hi2inv, hi5inv, bw)
      ax = 0; ay = 0; az = 0; pot = 0
      do k = 1, m
        j = nbr_list(k1 + k - 1)
        if (j == i) cycle
        r2 = bx(k)**2 + by(k)**2 + bz(k)**2
        if (r2 <= 0.0_dp) cycle
        r = sqrt(r2)
        q = r / hi
        gij = ci * bw(k)
        if (q < 2.0_dp) then
          call softened_table(q, p, dp_)
          dphi = (p + 1.0_dp / q) / hi
          ddphi = (dp_ - 1.0_dp / (q * q)) * hi2inv
          gij = gij - 0.5_dp * mi * am(j) * ddphi / r
          pot = pot + 0.5_dp * am(j) * dphi
          sums(3*n + j) = sums(3*n + j) + 0.5_dp * mi * dphi
        end if
        ax = ax + gij * bx(k)
        ay = ay + gij * by(k)
        az = az + gij * bz(k)
        sums(j) = sums(j) - gij * bx(k)
        sums(n + j) = sums(n + j) - gij * by(k)
        sums(2*n + j) = sums(2*n + j) - gij * bz(k)
      end do
      sums(i) = sums(i) + ax
      sums(n + i) = sums(n + i) + ay
      sums(2*n + i) = sums(2*n + i) + az
      sums(3*n + i) = sums(3*n + i) + pot
    end do
  end subroutine list_terms

  !> phi_s = -erfc(r/(2 rs))/r + erfc(r_cut/(2 rs))/r_cut over the pairs r < rcut, gathered by
  !> each owner from the 27 cells around it on a grid of cells >= rcut (every rank builds the
  !> same grid from all particles, and visits a cell's particles in index order): the
  !> potential into sums(3n+1:4n), the accelerations into sums(4n+1:7n).
  subroutine short_range_pairs(n, rs, rcut)
    integer, intent(in) :: n
    real(dp), intent(in) :: rs, rcut
    real(dp) :: lo(3), hi(3), csize, shift, rc2, dx, dy, dz, r2, r, xr, e, phis, dphis, &
         ax, ay, az, pot, inv2rs, c_exp
    integer :: nc(3), i, j, c, ci(3), a, b, cc, kk
    rc2 = rcut * rcut
    lo = [minval(x(1:n)), minval(y(1:n)), minval(z(1:n))]
    hi = [maxval(x(1:n)), maxval(y(1:n)), maxval(z(1:n))]
    csize = max(rcut, maxval(hi - lo) / real(max_cells, dp))
    nc = min(int((hi - lo) / csize) + 1, max_cells)
    call bin_particles(n, lo, csize, nc)
    inv2rs = 0.5_dp / rs
    c_exp = 1.0_dp / (sqrt(pi) * rs)
    shift = erfc(rcut * inv2rs) / rcut
    do i = n_lower, n_upper
      ci = cell_coords(x(i), y(i), z(i), lo, csize, nc)
      ax = 0; ay = 0; az = 0; pot = 0
      do c = max(ci(3) - 1, 0), min(ci(3) + 1, nc(3) - 1)
        do b = max(ci(2) - 1, 0), min(ci(2) + 1, nc(2) - 1)
          do a = max(ci(1) - 1, 0), min(ci(1) + 1, nc(1) - 1)
            cc = 1 + a + nc(1) * (b + nc(2) * c)
            do kk = cell_start(cc), cell_start(cc + 1) - 1
              j = cell_order(kk)
              dx = x(i) - x(j); dy = y(i) - y(j); dz = z(i) - z(j)
              r2 = dx*dx + dy*dy + dz*dz
              if (r2 >= rc2 .or. j == i .or. r2 <= 0.0_dp) cycle
              r = sqrt(r2)
              xr = r * inv2rs
              e = erfc(xr) / r
              phis = shift - e
              dphis = (e + c_exp * exp(-xr * xr)) / r
              pot = pot + am(j) * phis
              ax = ax - am(j) * dphis * dx / r
              ay = ay - am(j) * dphis * dy / r
              az = az - am(j) * dphis * dz / r
            end do
          end do
        end do
      end do
      sums(3*n + i) = sums(3*n + i) + pot
      sums(4*n + i) = ax
      sums(5*n + i) = ay
      sums(6*n + i) = az
    end do
  end subroutine short_range_pairs

  !> The cell (0-based, clamped) of a position.
  pure function cell_coords(xp, yp, zp, lo, csize, nc) result(ci)
    real(dp), intent(in) :: xp, yp, zp, lo(3), csize
    integer, intent(in) :: nc(3)
    integer :: ci(3)
    ci = min(max(int(([xp, yp, zp] - lo) / csize), 0), nc - 1)
  end function cell_coords

  !> Counting sort of all particles into the cells: cell_order(cell_start(c):cell_start(c+1)-1)
  !> are the particles of cell c in increasing index.
  subroutine bin_particles(n, lo, csize, nc)
    integer, intent(in) :: n, nc(3)
    real(dp), intent(in) :: lo(3), csize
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
      cell_order(fill(c)) = i
      fill(c) = fill(c) + 1
    end do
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
    character(len=32) :: ev
    integer :: lev, st
    call get_environment_variable('SC_RSCELLS', ev, lev, st)
    if (st == 0) read(ev, *) rs_cells
    call get_environment_variable('SC_CUT', ev, lev, st)
    if (st == 0) read(ev, *) cut_in_rs
    call get_environment_variable('SC_ZETA', ev, lev, st)
    if (st == 0) read(ev, *) zeta_on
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
      deallocate(zeta, sums, cell_order, cell_of)
    end if
    allocate(zeta(n), sums(7 * n), cell_order(n), cell_of(n))
  end subroutine ensure_work

  subroutine ensure_list_buffers()
    integer :: need
    need = longest_list()
    if (allocated(bx)) then
      if (size(bx) >= need) return
      deallocate(bx, by, bz, bw)
    end if
    allocate(bx(need), by(need), bz(need), bw(need))
  end subroutine ensure_list_buffers

  include 'kernel_spline.inc'
  include 'kernel_wendland.inc'
  include 'kernel_blocks.inc'

end module gravity_short
