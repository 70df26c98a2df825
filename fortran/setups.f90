!> setups: the setup dispatch by 3-letter INAME (spec §9.13) and the setups of
!> single stars, SETUP1ES and SETUP1EM, with OPTHP2's smoothing-length passes
!> (spec §9.3, §9.5, §9.6). Particle placement lives in setups_single; this
!> module puts the particles into the state and starts the leapfrog (LFSTART).
!> The ten binary and collision setups (2cs 2cm 2cr 2qs 2qm 2qr 2i1 2iq hy1 hyq,
!> spec §9.7-§9.10) live in setups_binary.
!> INAME 'erg' (StarSmasher's) builds a star from a MESA profile (module setups_profile).
!> INAME 'arr' (not a legacy code) starts from particles the caller loaded into
!> the state (Python-built initial conditions): only LFSTART runs.
!> Run-time parameters: N, NNOPT, GAM, AMNS, RNS (module params).
module setups
  use kinds, only: dp
  use params, only: n_input, nnopt, gam, amns, rns, quiet
  use state, only: allocate_state, npart, nleft, x, y, z, am, hp, a, vx, vy, vz, t, nit, nout
  use parallel, only: gravquant, is_root
  use neighbours, only: nene, adjust
  use integrator, only: lfstart
  use setups_single, only: setup1es_particles, setup1em_particles, opthp2_guess
  use setups_binary, only: setup2cs, setup2cm, setup2cr, setup2qs, setup2qm, setup2qr, &
       setup2i1, setup2iq, setuphyp1, setuphypq
  use setups_profile, only: setuperg
  implicit none
  private

  character(len=3), parameter, public :: built_inames(13) = ['1es', '1em', '2cs', '2cm', &
       '2cr', '2qs', '2qm', '2qr', '2i1', '2iq', 'hy1', 'hyq', 'erg']
  character(len=3), parameter, public :: known_inames(13) = ['1em', '1es', '2cs', '2cm', &
       '2cr', '2qs', '2qm', '2qr', '2i1', '2iq', 'hy1', 'hyq', 'erg']

  public :: run_setup, setup1es, setup1em, opthp2

contains

  !> Build the initial state of a new run for `code`; ierr /= 0 with a message otherwise.
  subroutine run_setup(code, ierr, errmsg)
    character(len=3), intent(in) :: code
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    ierr = 0; errmsg = ''
    select case (code)
    case ('1es')
      call setup1es(ierr, errmsg)
    case ('1em')
      call setup1em(ierr, errmsg)
    case ('2cs')
      call setup2cs(ierr, errmsg)
    case ('2cm')
      call setup2cm(ierr, errmsg)
    case ('2cr')
      call setup2cr(ierr, errmsg)
    case ('2qs')
      call setup2qs(ierr, errmsg)
    case ('2qm')
      call setup2qm(ierr, errmsg)
    case ('2qr')
      call setup2qr(ierr, errmsg)
    case ('2i1')
      call setup2i1(ierr, errmsg)
    case ('2iq')
      call setup2iq(ierr, errmsg)
    case ('hy1')
      call setuphyp1(ierr, errmsg)
    case ('hyq')
      call setuphypq(ierr, errmsg)
    case ('erg')
      call setuperg(ierr, errmsg)
    case ('arr')
      ! particles given by the caller (api sc_load_particles: Python-built initial conditions)
      if (npart < 1) then
        ierr = 2
        errmsg = 'initial conditions: no particles loaded'
        return
      end if
      call gravquant(npart)
      call lfstart()
    case default
      ierr = 2
      errmsg = "sph.init: unknown INAME='"//code//"' (known: 1em 1es 2cs 2cm 2cr 2qs 2qm 2qr 2i1 2iq hy1 hyq erg)"
      return
    end select
    if (ierr /= 0) return
    t = 0; nit = 0; nout = 0
  end subroutine run_setup

  !> Copy placed particles into a freshly allocated state, at rest.
  subroutine adopt(np, px, py, pz, pm, ph, pa)
    integer, intent(in) :: np
    real(dp), intent(in) :: px(:), py(:), pz(:), pm(:), ph(:), pa(:)
    call allocate_state(np)
    x = px(1:np); y = py(1:np); z = pz(1:np)
    am = pm(1:np); hp = ph(1:np); a = pa(1:np)
    vx = 0; vy = 0; vz = 0
    nleft = np
  end subroutine adopt

  !> SETUP1ES: a single star on a lattice with varying masses (spec §9.6).
  subroutine setup1es(ierr, errmsg)
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer :: np
    real(dp), allocatable :: px(:), py(:), pz(:), pm(:), ph(:), pa(:)
    call setup1es_particles(n_input, nnopt, gam, amns, rns, np, px, py, pz, pm, ph, pa, ierr, errmsg, &
         verbose=is_root() .and. .not. quiet)
    if (ierr /= 0) return
    call adopt(np, px, py, pz, pm, ph, pa)
    call gravquant(npart)
    call lfstart()
  end subroutine setup1es

  !> SETUP1EM: a single star of equal-mass Monte Carlo particles (spec §9.5).
  subroutine setup1em(ierr, errmsg)
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer :: np
    real(dp), allocatable :: px(:), py(:), pz(:), pm(:), ph(:), pa(:)
    call setup1em_particles(n_input, nnopt, gam, amns, rns, np, px, py, pz, pm, ph, pa, ierr, errmsg, &
         verbose=is_root() .and. .not. quiet)
    if (ierr /= 0) return
    call adopt(np, px, py, pz, pm, ph, pa)
    call gravquant(npart)
    call opthp2(ierr, errmsg)
    if (ierr /= 0) return
    call lfstart()
  end subroutine setup1em

  !> OPTHP2 (spec §9.3): initial h from the polytrope's number density, then 10 (NENE, ADJUST) passes.
  subroutine opthp2(ierr, errmsg)
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer :: pass
    call opthp2_guess(npart, x, y, z, nnopt, gam, amns, rns, hp, ierr, errmsg)
    if (ierr /= 0) return
    do pass = 1, 10
      call nene(.false., h_passes=.true.)
      call adjust()
      if (is_root() .and. .not. quiet) write(*, '(a,i3,a,2es16.8)') ' OPTHP2: pass', pass, &
           ' HPMIN, HPMAX=', minval(hp), maxval(hp)
    end do
  end subroutine opthp2

end module setups
