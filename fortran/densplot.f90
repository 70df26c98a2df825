!> density_plot: DENSPLOT (spec §10.8), a legacy density grid of the whole system,
!> written as densNNNN.dat every NDENSPLOT iterations (rank 0).
!>
!> The original has the routine but never calls it (§10.1); here it is an option of
!> the run: NDENSPLOT > 0 in &INPUT writes a grid after every NDENSPLOT-th iteration
!> (NIT a multiple of NDENSPLOT), from OUTPUT, after ENOUT and before the dumps.
!>
!> Grid (§10.8, defaults of the original): DENS_NX x DENS_NY x DENS_NZ = 96 x 96 x 48
!> nodes over x, y in [-4, 4] and z in [-2, 2], spacing 1/12. Node n >= 1 sits at
!> x = -XHALF + n dx (no node at -XHALF, node NX at +XHALF). Each particle adds
!> m W(|r_node - r_p|/h)/h^3 (analytic kernel, §2) to the nodes within INT(2h/dx) + 1
!> nodes of its base node INT((x + XHALF)/dx) in each dimension (truncation toward
!> zero, as the original). The densities are scaled to INT(rho 254.9/rho_max) with
!> rho_max the grid maximum (or DENS_RHOSCALE when > 0, clamped to 0..254) and
!> written as default 4-byte INTEGERs (§11 B25 reproduced): one Fortran unformatted
!> sequential record of NX*NY*NZ int32, x fastest. File name 'dens' + NIT in 4 digits
!> + '.dat' (more digits when NIT > 9999, where the original's I4 gave asterisks).
!>
!> The grid shape, box and scale are module variables (spec §1.5 asks for run-time
!> sizes; they are not namelist variables yet). Run-time parameter used: NDENSPLOT.
!>
!> MPI: like OUTPUT, no communication; every rank holds all particles (replicated
!> data), so rank 0 alone computes and writes the grid and the other ranks return.
module density_plot
  use, intrinsic :: iso_fortran_env, only: int32
  use kinds, only: dp
  use params, only: ndensplot
  use state, only: npart, nit, x, y, z, am, hp
  use parallel, only: is_root, abort_run
  use kernel, only: w
  implicit none
  private

  public :: densplot, densplot_due, densplot_grid, densplot_scale, densplot_filename

  !> Grid nodes per dimension and half-widths of the box [length] (§10.8 defaults).
  integer, public :: dens_nx = 96, dens_ny = 96, dens_nz = 48
  real(dp), public :: dens_xhalf = 4, dens_yhalf = 4, dens_zhalf = 2
  !> > 0: a fixed density for the value 254.9 instead of the grid maximum (§10.8 option).
  real(dp), public :: dens_rhoscale = 0

contains

  !> True when this iteration writes a grid: NDENSPLOT > 0 and NIT a multiple of it.
  logical function densplot_due()
    densplot_due = .false.
    if (ndensplot > 0) densplot_due = (mod(nit, ndensplot) == 0)
  end function densplot_due

  !> The file name of the grid of iteration `iter`: densNNNN.dat.
  pure function densplot_filename(iter) result(fname)
    integer, intent(in) :: iter
    character(len=:), allocatable :: fname
    character(len=32) :: buf
    if (iter >= 0 .and. iter <= 9999) then
      write(buf, '(a,i4.4,a)') 'dens', iter, '.dat'
    else
      write(buf, '(a,i0,a)') 'dens', iter, '.dat'
    end if
    fname = trim(buf)
  end function densplot_filename

  !> DENSPLOT: compute the grid of the current particles and write densNNNN.dat (rank 0).
  subroutine densplot()
    real(dp), allocatable :: rhog(:,:,:)
    integer(int32), allocatable :: igrid(:,:,:)
    character(len=:), allocatable :: fname
    character(len=256) :: iom
    integer :: unit, ios

    if (.not. is_root()) return
    if (npart < 1) return
    allocate(rhog(dens_nx, dens_ny, dens_nz), igrid(dens_nx, dens_ny, dens_nz))
    call densplot_grid(npart, x(1:npart), y(1:npart), z(1:npart), am(1:npart), hp(1:npart), rhog)
    call densplot_scale(rhog, dens_rhoscale, igrid)
    fname = densplot_filename(nit)
    open(newunit=unit, file=fname, form='unformatted', access='sequential', status='replace', &
         action='write', iostat=ios, iomsg=iom)
    if (ios == 0) write(unit, iostat=ios, iomsg=iom) igrid
    if (ios == 0) then
      close(unit, iostat=ios, iomsg=iom)
    else
      close(unit)
    end if
    if (ios /= 0) call abort_run('DENSPLOT: '//fname//': cannot write: '//trim(iom), 3)
  end subroutine densplot

  !> SPH density on the DENSPLOT nodes (§10.8): rhog(i,j,k) = sum_p m_p W(d/h_p)/h_p^3,
  !> d = distance from node (i,j,k) to particle p, over the nodes within the particle's
  !> stencil. Particles whose stencil misses the grid contribute nothing.
  pure subroutine densplot_grid(n, px, py, pz, pm, ph, rhog)
    integer, intent(in) :: n
    real(dp), intent(in) :: px(n), py(n), pz(n), pm(n), ph(n)
    real(dp), intent(out) :: rhog(:,:,:)
    integer :: p, i, j, k, nx, ny, nz, ib, jb, kb, nhx, nhy, nhz
    integer :: i1, i2, j1, j2, k1, k2
    real(dp) :: dx, dy, dz, h, hinv, fac, xn, yn, zn, dyz2, dz2

    nx = size(rhog, 1); ny = size(rhog, 2); nz = size(rhog, 3)
    dx = 2 * dens_xhalf / nx
    dy = 2 * dens_yhalf / ny
    dz = 2 * dens_zhalf / nz
    rhog = 0
    do p = 1, n
      h = ph(p)
      if (.not. h > 0) cycle
      ! Stencil half-widths and base nodes; reject before any INT() could overflow.
      if (2 * h / dx > nx .or. 2 * h / dy > ny .or. 2 * h / dz > nz) then
        nhx = nx; nhy = ny; nhz = nz
      else
        nhx = int(2 * h / dx) + 1
        nhy = int(2 * h / dy) + 1
        nhz = int(2 * h / dz) + 1
      end if
      if (.not. (abs(px(p)) < 2 * dens_xhalf + 2 * h .and. abs(py(p)) < 2 * dens_yhalf + 2 * h &
           .and. abs(pz(p)) < 2 * dens_zhalf + 2 * h)) cycle
      ib = int((px(p) + dens_xhalf) / dx)
      jb = int((py(p) + dens_yhalf) / dy)
      kb = int((pz(p) + dens_zhalf) / dz)
      i1 = max(1, ib - nhx); i2 = min(nx, ib + nhx)
      j1 = max(1, jb - nhy); j2 = min(ny, jb + nhy)
      k1 = max(1, kb - nhz); k2 = min(nz, kb + nhz)
      if (i1 > i2 .or. j1 > j2 .or. k1 > k2) cycle
      hinv = 1 / h
      fac = pm(p) * hinv**3
      do k = k1, k2
        zn = -dens_zhalf + k * dz
        dz2 = (zn - pz(p))**2
        do j = j1, j2
          yn = -dens_yhalf + j * dy
          dyz2 = dz2 + (yn - py(p))**2
          do i = i1, i2
            xn = -dens_xhalf + i * dx
            rhog(i, j, k) = rhog(i, j, k) + fac * w(sqrt(dyz2 + (xn - px(p))**2) * hinv)
          end do
        end do
      end do
    end do
  end subroutine densplot_grid

  !> The legacy scaling (§10.8): INT(rho 254.9/rho_max), rho_max = the grid maximum when
  !> rhoscale <= 0, else rhoscale (then clamped to 0..254). An empty grid gives zeros.
  pure subroutine densplot_scale(rhog, rhoscale, igrid)
    real(dp), intent(in) :: rhog(:,:,:)
    real(dp), intent(in) :: rhoscale
    integer(int32), intent(out) :: igrid(:,:,:)
    real(dp) :: rmax
    rmax = rhoscale
    if (.not. rmax > 0) rmax = maxval(rhog)
    if (.not. rmax > 0) then
      igrid = 0
      return
    end if
    igrid = int(min(max(rhog * (254.9_dp / rmax), 0.0_dp), 254.0_dp), int32)
  end subroutine densplot_scale

end module density_plot
