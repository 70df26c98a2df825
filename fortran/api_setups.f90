!> api_setups: the f2py surface of the single-star initial conditions (spec §9.1-§9.3,
!> §9.5, §9.6): RAN1 sequences, POLY, and the SETUP1ES / SETUP1EM / OPTHP2 particle
!> placement, for Python (starcrash._core) and its tests.
!>
!> Plain external subroutines with explicit-shape arguments only, so f2py needs no
!> knowledge of the modules behind them. Reals are written real(8) (= real64 in
!> gfortran, kinds.dp) because f2py maps literal kinds without a .f2py_f2cmap.
!> Every routine that can fail returns ierr (0 = success) and a one-line errmsg.
!> Run-time parameters: none beyond the arguments.

!> The first n values of RAN1 from IDUM = seed (seed <= 0 restarts the sequence),
!> each a float32 value held in float64.
subroutine sc_ran1_sequence(seed, n, out)
  use random, only: ran1
  implicit none
  integer, intent(in)  :: seed, n
  real(8), intent(out) :: out(n)
  !f2py intent(in) seed, n
  !f2py intent(out) out
  !f2py depend(n) out
  integer :: idum, i
  idum = seed
  do i = 1, n
    out(i) = ran1(idum)
  end do
end subroutine sc_ran1_sequence

!> POLY(n, M, R, NR): density table rhotab(1:nr) at r_t = R (t-1)/(nr-1) and K.
subroutine sc_poly(npoly, amass, radius, nr, rhotab, kpoly, ierr, errmsg)
  use polytrope, only: poly
  implicit none
  real(8),            intent(in)  :: npoly, amass, radius
  integer,            intent(in)  :: nr
  real(8),            intent(out) :: rhotab(nr)
  real(8),            intent(out) :: kpoly
  integer,            intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(in) npoly, amass, radius, nr
  !f2py intent(out) rhotab, kpoly, ierr, errmsg
  !f2py depend(nr) rhotab
  if (nr < 1) then
    kpoly = 0
    ierr = 1
    errmsg = 'POLY: the table length NR must be >= 3'
    return
  end if
  call poly(npoly, amass, radius, nr, rhotab, kpoly, ierr, errmsg)
end subroutine sc_poly

!> Number of particles SETUP1ES keeps for the requested N = nreq (-1 when the setup
!> would reject GAM, AMNS, RNS or N).
subroutine sc_setup1es_count(nreq, gam, amns, rns, np)
  use setups_single, only: lattice_count_1es
  implicit none
  integer, intent(in)  :: nreq
  real(8), intent(in)  :: gam, amns, rns
  integer, intent(out) :: np
  !f2py intent(in) nreq, gam, amns, rns
  !f2py intent(out) np
  np = -1
  if (.not. (gam > 1 .and. amns > 0)) return
  np = lattice_count_1es(nreq, rns)
end subroutine sc_setup1es_count

!> Lattice spacing s = RNS/(N/12)**0.333 and k_max = INT(1.23 RNS/s) of SETUP1ES.
subroutine sc_lattice_spacing(nreq, rns, s, kmax)
  use setups_single, only: lattice_spacing
  implicit none
  integer, intent(in)  :: nreq
  real(8), intent(in)  :: rns
  real(8), intent(out) :: s
  integer, intent(out) :: kmax
  !f2py intent(in) nreq, rns
  !f2py intent(out) s, kmax
  s = 0
  kmax = 0
  if (nreq < 1 .or. .not. (rns > 0)) return
  s = lattice_spacing(nreq, rns)
  kmax = int(1.23d0 * rns / s)
end subroutine sc_lattice_spacing

!> SETUP1ES particles in the first np entries of nmax-long arrays (positions with the
!> COM at the origin, masses, h, A). ierr /= 0 also when np would exceed nmax.
subroutine sc_setup1es(nreq, nnopt, gam, amns, rns, nmax, np, x, y, z, am, hp, a, &
                       ierr, errmsg)
  use setups_single, only: single_star_into
  implicit none
  integer,            intent(in)  :: nreq, nnopt, nmax
  real(8),            intent(in)  :: gam, amns, rns
  integer,            intent(out) :: np
  real(8),            intent(out) :: x(nmax), y(nmax), z(nmax)
  real(8),            intent(out) :: am(nmax), hp(nmax), a(nmax)
  integer,            intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(in) nreq, nnopt, gam, amns, rns, nmax
  !f2py intent(out) np, x, y, z, am, hp, a, ierr, errmsg
  !f2py depend(nmax) x, y, z, am, hp, a
  call single_star_into('1es', nreq, nnopt, gam, amns, rns, nmax, np, x, y, z, am, hp, a, &
       ierr, errmsg)
end subroutine sc_setup1es

!> SETUP1EM particles (equal masses, OPTHP2 initial h) in nmax-long arrays.
subroutine sc_setup1em(nreq, nnopt, gam, amns, rns, nmax, np, x, y, z, am, hp, a, &
                       ierr, errmsg)
  use setups_single, only: single_star_into
  implicit none
  integer,            intent(in)  :: nreq, nnopt, nmax
  real(8),            intent(in)  :: gam, amns, rns
  integer,            intent(out) :: np
  real(8),            intent(out) :: x(nmax), y(nmax), z(nmax)
  real(8),            intent(out) :: am(nmax), hp(nmax), a(nmax)
  integer,            intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(in) nreq, nnopt, gam, amns, rns, nmax
  !f2py intent(out) np, x, y, z, am, hp, a, ierr, errmsg
  !f2py depend(nmax) x, y, z, am, hp, a
  call single_star_into('1em', nreq, nnopt, gam, amns, rns, nmax, np, x, y, z, am, hp, a, &
       ierr, errmsg)
end subroutine sc_setup1em

!> OPTHP2 initial smoothing lengths for n particles (positions about the star).
subroutine sc_opthp2_guess(n, x, y, z, nnopt, gam, amns, rns, hp, ierr, errmsg)
  use setups_single, only: opthp2_guess
  implicit none
  integer,            intent(in)  :: n, nnopt
  real(8),            intent(in)  :: x(n), y(n), z(n)
  real(8),            intent(in)  :: gam, amns, rns
  real(8),            intent(out) :: hp(n)
  integer,            intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(in) x, y, z, nnopt, gam, amns, rns
  !f2py intent(out) hp, ierr, errmsg
  !f2py depend(n) hp
  call opthp2_guess(n, x, y, z, nnopt, gam, amns, rns, hp, ierr, errmsg)
end subroutine sc_opthp2_guess

!> The SETUP1EM Monte Carlo test vector (spec §9.5): run exactly ntries tries from
!> IDUM = -2391 with the POLY table of GAM (M = R = 1); naccept is the number
!> accepted, and the first k accepted points (unit sphere, before any COM shift) are
!> pts(:, 1:k) with their 1-based try numbers tries(1:k) (0 where fewer accepted).
subroutine sc_1em_first_points(gam, ntries, k, naccept, tries, pts, ierr, errmsg)
  use setups_single, only: polytrope_table, mc_try, seed_setup
  implicit none
  real(8),            intent(in)  :: gam
  integer,            intent(in)  :: ntries, k
  integer,            intent(out) :: naccept
  integer,            intent(out) :: tries(k)
  real(8),            intent(out) :: pts(3, k)
  integer,            intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(in) gam, ntries, k
  !f2py intent(out) naccept, tries, pts, ierr, errmsg
  !f2py depend(k) tries, pts
  real(8), allocatable :: rhotab(:)
  real(8) :: kpoly, px, py, pz
  integer :: idum, itry
  logical :: ok
  naccept = 0
  tries = 0
  pts = 0
  call polytrope_table('1em', gam, 1.0d0, 1.0d0, rhotab, kpoly, ierr, errmsg)
  if (ierr /= 0) return
  idum = seed_setup
  do itry = 1, ntries
    call mc_try(idum, rhotab, ok, px, py, pz)
    if (ok) then
      naccept = naccept + 1
      if (naccept <= k) then
        tries(naccept) = itry
        pts(:, naccept) = [px, py, pz]
      end if
    end if
  end do
end subroutine sc_1em_first_points
