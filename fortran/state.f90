!> state: the particle arrays and global scalars of a run (spec §1.1, §1.2).
!>
!> Every rank holds the full particle arrays (replicated data, as in the
!> original); work is split over owner ranges (parallel module) and the partial
!> sums are all-reduced. Arrays are allocated at run time from N.
module state
  use kinds, only: dp
  implicit none
  private

  integer,  public :: npart = 0      !< N, current particle count
  integer,  public :: nleft = 0      !< particles 1..NLEFT are star 1
  integer,  public :: nit = 0        !< iterations done
  integer,  public :: nout = 0       !< index of the next outNNN.sph
  integer,  public :: initgr = 0     !< radiation-reaction start-up counter
  real(dp), public :: t = 0          !< time (float64, spec §11 P1)
  real(dp), public :: dt = 0         !< current step
  real(dp), public :: omega2 = 0     !< Omega^2 of NRELAX = 2
  real(dp), public :: q2(6) = 0, q3(6) = 0  !< STF quadrupole derivatives (xx,xy,xz,yy,yz,zz)

  real(dp), allocatable, public :: x(:), y(:), z(:)
  real(dp), allocatable, public :: vx(:), vy(:), vz(:)        !< leapfrog v, half a step ahead
  real(dp), allocatable, public :: ux(:), uy(:), uz(:)        !< coordinate velocity dx/dt
  real(dp), allocatable, public :: am(:), hp(:), a(:)         !< mass, h, entropic variable
  real(dp), allocatable, public :: rho(:), por2(:), grpot(:)
  real(dp), allocatable, public :: vxdot(:), vydot(:), vzdot(:), adot(:)
  real(dp), allocatable, public :: gx(:), gy(:), gz(:)
  real(dp), allocatable, public :: divv(:), curlv(:), uijmax(:)
  real(dp), allocatable, public :: freacx(:), freacy(:), freacz(:) !< NGRAVRAD = 1 only (ensure_freac)
  real(dp), allocatable, public :: alphaav(:)  !< per-particle AV alpha, NAV = 4 only (ensure_alphaav)
  real(dp), allocatable, public :: hprev(:)    !< h of the solve before the last, NGRADH = 1 (module gradh)
  real(dp), allocatable, public :: molweight(:)   !< mean molecular weight, NEOS = 1 only (ensure_molweight)
  real(dp), allocatable, public :: vxs(:), vys(:), vzs(:)     !< output scratch (ENOUT)
  real(dp), allocatable, public :: xm2(:), ym2(:), zm2(:)     !< output scratch (ENOUT, GWOUT)
  integer,  allocatable, public :: nn(:)                      !< neighbours incl. self; 0 = off the cell grid

  ! --- the memory order of the particles (module particle_order, PARTICLEORDER): slot i of
  ! every array above holds the particle the user numbers user_of(i), user k sits in slot
  ! slot_of(k); both are allocated only once the particles were reordered (reordered = .true.;
  ! before that slot = user number). Every output (dumps, restart.aux, the messages that name a
  ! particle, the Python API) goes through them, so the user's numbering never changes.
  logical, public :: reordered = .false.
  integer, allocatable, public :: user_of(:), slot_of(:)

  ! --- softened point masses (MCO; their gravity: module point_masses)
  integer, public :: nptm = 0   !< the number of point masses
  real(dp), allocatable, public :: ptm_m(:), ptm_x(:), ptm_y(:), ptm_z(:), ptm_vx(:), &
       ptm_vy(:), ptm_vz(:), ptm_h(:), ptm_ax(:), ptm_ay(:), ptm_az(:), ptm_pot(:)
  integer, parameter, public :: ptm_fields = 11   !< values per point mass in the dumps

  public :: allocate_state, free_state, ensure_freac, ensure_alphaav, ensure_molweight
  public :: user_number, slot_number, in_user_order, store_in_user_order

  !> The first n values of a per-particle array in the user's numbering (real or integer).
  interface in_user_order
    module procedure in_user_order_real, in_user_order_int
  end interface in_user_order
  public :: clear_point_masses, add_point_mass, point_mass_record, set_point_masses

contains

  !> Allocate every particle array for n particles and zero it.
  subroutine allocate_state(n)
    integer, intent(in) :: n
    call free_state()
    allocate(x(n), y(n), z(n), vx(n), vy(n), vz(n), ux(n), uy(n), uz(n), &
         am(n), hp(n), a(n), rho(n), por2(n), grpot(n), vxdot(n), vydot(n), vzdot(n), &
         adot(n), gx(n), gy(n), gz(n), divv(n), curlv(n), uijmax(n), &
         vxs(n), vys(n), vzs(n), xm2(n), ym2(n), zm2(n), nn(n))
    x = 0; y = 0; z = 0; vx = 0; vy = 0; vz = 0; ux = 0; uy = 0; uz = 0
    am = 0; hp = 0; a = 0; rho = 0; por2 = 0; grpot = 0
    vxdot = 0; vydot = 0; vzdot = 0; adot = 0; gx = 0; gy = 0; gz = 0
    divv = 0; curlv = 0; uijmax = 0
    vxs = 0; vys = 0; vzs = 0; xm2 = 0; ym2 = 0; zm2 = 0; nn = 0
    npart = n
  end subroutine allocate_state

  subroutine free_state()
    if (allocated(x)) deallocate(x, y, z, vx, vy, vz, ux, uy, uz, am, hp, a, rho, por2, &
         grpot, vxdot, vydot, vzdot, adot, gx, gy, gz, divv, curlv, uijmax, &
         vxs, vys, vzs, xm2, ym2, zm2, nn)
    if (allocated(freacx)) deallocate(freacx, freacy, freacz)
    if (allocated(alphaav)) deallocate(alphaav)
    if (allocated(hprev)) deallocate(hprev)
    if (allocated(molweight)) deallocate(molweight)
    if (allocated(user_of)) deallocate(user_of, slot_of)
    reordered = .false.
    call clear_point_masses()
    npart = 0
  end subroutine free_state

  !> The user's number of the particle in slot i (what every message and output names).
  integer function user_number(i)
    integer, intent(in) :: i
    user_number = i
    if (reordered) user_number = user_of(i)
  end function user_number

  !> The slot of the particle the user numbers k.
  integer function slot_number(k)
    integer, intent(in) :: k
    slot_number = k
    if (reordered) slot_number = slot_of(k)
  end function slot_number

  function in_user_order_real(values, n) result(out)
    real(dp), intent(in) :: values(:)
    integer, intent(in) :: n
    real(dp), allocatable :: out(:)
    if (reordered) then
      out = values(slot_of(1:n))
    else
      out = values(1:n)
    end if
  end function in_user_order_real

  !> The inverse of in_user_order: dest(slot of k) = values(k), k = 1..size(values).
  subroutine store_in_user_order(values, dest)
    real(dp), intent(in) :: values(:)
    real(dp), intent(inout) :: dest(:)
    integer :: n
    n = size(values)
    if (reordered) then
      dest(slot_of(1:n)) = values
    else
      dest(1:n) = values
    end if
  end subroutine store_in_user_order

  function in_user_order_int(values, n) result(out)
    integer, intent(in) :: values(:)
    integer, intent(in) :: n
    integer, allocatable :: out(:)
    if (reordered) then
      out = values(slot_of(1:n))
    else
      out = values(1:n)
    end if
  end function in_user_order_int

  !> The radiation-reaction force FREAC exists only in runs that use it (NGRAVRAD = 1:
  !> 24 bytes per particle less elsewhere); zero when first made.
  subroutine ensure_freac()
    if (allocated(freacx)) then
      if (size(freacx) == npart) return
      deallocate(freacx, freacy, freacz)
    end if
    allocate(freacx(npart), freacy(npart), freacz(npart))
    freacx = 0; freacy = 0; freacz = 0
  end subroutine ensure_freac

  !> The per-particle viscosity coefficient of the Cullen-Dehnen switch (NAV = 4) exists only
  !> in runs that use it; `initial` (the switch's maximum, ALPHA) where first made.
  subroutine ensure_alphaav(initial)
    real(dp), intent(in) :: initial
    if (allocated(alphaav)) then
      if (size(alphaav) == npart) return
      deallocate(alphaav)
    end if
    allocate(alphaav(npart))
    alphaav = initial
  end subroutine ensure_alphaav

  !> The mean molecular weight of each particle exists only in runs with NEOS = 1; `initial`
  !> where first made (the setups and the restart read then set it).
  subroutine ensure_molweight(initial)
    real(dp), intent(in) :: initial
    if (allocated(molweight)) then
      if (size(molweight) == npart) return
      deallocate(molweight)
    end if
    allocate(molweight(npart))
    molweight = initial
  end subroutine ensure_molweight

  subroutine clear_point_masses()
    nptm = 0
    if (allocated(ptm_m)) deallocate(ptm_m, ptm_x, ptm_y, ptm_z, ptm_vx, ptm_vy, ptm_vz, &
         ptm_h, ptm_ax, ptm_ay, ptm_az, ptm_pot)
    allocate(ptm_m(0), ptm_x(0), ptm_y(0), ptm_z(0), ptm_vx(0), ptm_vy(0), ptm_vz(0), &
         ptm_h(0), ptm_ax(0), ptm_ay(0), ptm_az(0), ptm_pot(0))
  end subroutine clear_point_masses

  !> One more point mass of mass m and softening h at (px, py, pz), at rest.
  subroutine add_point_mass(m, px, py, pz, h)
    real(dp), intent(in) :: m, px, py, pz, h
    if (.not. allocated(ptm_m)) call clear_point_masses()
    ptm_m = [ptm_m, m]; ptm_x = [ptm_x, px]; ptm_y = [ptm_y, py]; ptm_z = [ptm_z, pz]
    ptm_vx = [ptm_vx, 0.0_dp]; ptm_vy = [ptm_vy, 0.0_dp]; ptm_vz = [ptm_vz, 0.0_dp]
    ptm_h = [ptm_h, h]
    ptm_ax = [ptm_ax, 0.0_dp]; ptm_ay = [ptm_ay, 0.0_dp]; ptm_az = [ptm_az, 0.0_dp]
    ptm_pot = [ptm_pot, 0.0_dp]
    nptm = nptm + 1
  end subroutine add_point_mass

  !> The point masses from rec(ptm_fields, k) (the dump record's order).
  subroutine set_point_masses(k, rec)
    integer, intent(in) :: k
    real(dp), intent(in) :: rec(ptm_fields, k)
    call clear_point_masses()
    if (k == 0) return
    deallocate(ptm_m, ptm_x, ptm_y, ptm_z, ptm_vx, ptm_vy, ptm_vz, ptm_h, ptm_ax, ptm_ay, &
         ptm_az, ptm_pot)
    ptm_m = rec(1, :); ptm_x = rec(2, :); ptm_y = rec(3, :); ptm_z = rec(4, :)
    ptm_vx = rec(5, :); ptm_vy = rec(6, :); ptm_vz = rec(7, :); ptm_h = rec(8, :)
    ptm_ax = rec(9, :); ptm_ay = rec(10, :); ptm_az = rec(11, :)
    allocate(ptm_pot(k))
    ptm_pot = 0
    nptm = k
  end subroutine set_point_masses

  !> The point masses as rec(ptm_fields, nptm) (the dump record's order).
  function point_mass_record() result(rec)
    real(dp), allocatable :: rec(:,:)
    integer :: c
    allocate(rec(ptm_fields, nptm))
    do c = 1, nptm
      rec(:, c) = [ptm_m(c), ptm_x(c), ptm_y(c), ptm_z(c), ptm_vx(c), ptm_vy(c), ptm_vz(c), &
           ptm_h(c), ptm_ax(c), ptm_ay(c), ptm_az(c)]
    end do
  end function point_mass_record

end module state
