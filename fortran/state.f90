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

  public :: allocate_state, free_state, ensure_freac, ensure_alphaav, ensure_molweight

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
    npart = 0
  end subroutine free_state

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

end module state
