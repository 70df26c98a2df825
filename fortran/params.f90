!> params: the run-time parameters of a run.
!>
!> Holds the 32 variables of the legacy &INPUT namelist (spec §1.3), the INAME of
!> &INITT (spec §1.4) and the settings that StarCrash 1.0 fixed at compile time
!> (spec §1.5) and that are run-time choices here, read as optional extra
!> variables of &INPUT so that old files keep working:
!>   NGRAV     gravity-grid nodes per dimension that carry mass (FFT grid 2*NGRAV)
!>   NNMAX     neighbour-list cap (default 200)
!>   NITCH     iterations between restart.sph checkpoints (default 25)
!>   DUMPBYTES 4 (legacy float32 layout, default) or 8 (exact restarts)
module params
  use kinds, only: dp
  implicit none
  private

  ! --- &INPUT (spec §1.3), in the order of the namelist ---
  real(dp), public :: tf = 0, dtout = 0, gam = 2
  integer,  public :: n_input = 0, nnopt = 48, nav = 0
  real(dp), public :: alpha = 0, beta = 0, eta2 = 0
  integer,  public :: ngr = 1
  real(dp), public :: xgrmin = -2, xgrmax = 2, ygrmin = -2, ygrmax = 2, zgrmin = -2, zgrmax = 2
  real(dp), public :: xgrlim = 0, ygrlim = 0, zgrlim = 0
  real(dp), public :: hmin = -1, hmax = -1
  integer,  public :: nrelax = 0
  real(dp), public :: trelax = 0, sep0 = 0, qdar = 1, amns = 1, rns = 1, rp = 0, vpeak = 0
  real(dp), public :: treloff = 1e30_dp
  integer,  public :: ngravrad = 0
  real(dp), public :: sol = 1000

  ! --- run-time replacements of compile-time constants (spec §1.5) ---
  integer,  public :: ngrav = 64
  integer,  public :: nnmax = 200
  integer,  public :: nitch = 25
  integer,  public :: dumpbytes = 4
  !> 1: subtract each particle's interaction with its own mesh cloud (README, differences)
  integer,  public :: gravself = 1
  !> .true. silences the per-call diagnostics of NENE/ADJUST/QGRAV (the Python driver's progress mode)
  logical,  public :: quiet = .false.
  !> also write restart.sph every CHECKMIN minutes of wall-clock time (0: off)
  real(dp), public :: checkmin = 0
  !> DENSPLOT (spec §10.8) grid every NDENSPLOT iterations (0: off)
  integer,  public :: ndensplot = 0

  ! --- &INITT ---
  character(len=3), public :: iname = '   '

  ! --- fixed constants of the algorithm (spec Appendix A) ---
  real(dp), parameter, public :: cn = 0.6_dp        !< Courant factor
  real(dp), parameter, public :: tiny = 1.0e-10_dp  !< TSTEP acceleration floor
  real(dp), parameter, public :: rhotiny = 1.0e-10_dp
  integer,  parameter, public :: nrgrid = 10000     !< POLY table length used by the setups

  public :: read_input_namelist, read_init_namelist, check_input

contains

  !> Read &INPUT from `filename` into the module variables.
  !> ierr /= 0 and a one-line `errmsg` naming the file on failure.
  subroutine read_input_namelist(filename, ierr, errmsg)
    character(len=*), intent(in)  :: filename
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer :: unit, ios
    character(len=256) :: iom
    integer :: n   !< the namelist's N: the requested particle count (n_input)
    ! The group refers to the module variables by host association, except N.
    namelist /input/ tf, dtout, gam, n, nnopt, nav, alpha, beta, eta2, ngr, &
         xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, &
         hmin, hmax, nrelax, trelax, sep0, qdar, amns, rns, rp, vpeak, treloff, &
         ngravrad, sol, ngrav, nnmax, nitch, dumpbytes, gravself, checkmin, ndensplot

    n = n_input
    errmsg = ''
    open(newunit=unit, file=filename, status='old', action='read', iostat=ios, iomsg=iom)
    if (ios /= 0) then
      ierr = 1
      errmsg = trim(filename)//': cannot open: '//trim(iom)
      return
    end if
    read(unit, nml=input, iostat=ios, iomsg=iom)
    close(unit)
    if (ios /= 0) then
      ierr = 2
      errmsg = trim(filename)//': malformed &INPUT namelist: '//trim(iom)
      return
    end if
    n_input = n
    ierr = 0
  end subroutine read_input_namelist

  !> Read &INITT (INAME) from `filename`.
  subroutine read_init_namelist(filename, ierr, errmsg)
    character(len=*), intent(in)  :: filename
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer :: unit, ios
    character(len=256) :: iom
    namelist /initt/ iname
    errmsg = ''
    open(newunit=unit, file=filename, status='old', action='read', iostat=ios, iomsg=iom)
    if (ios /= 0) then
      ierr = 1
      errmsg = trim(filename)//': cannot open: '//trim(iom)
      return
    end if
    read(unit, nml=initt, iostat=ios, iomsg=iom)
    close(unit)
    if (ios /= 0) then
      ierr = 2
      errmsg = trim(filename)//': malformed &INITT namelist: '//trim(iom)
      return
    end if
    ierr = 0
  end subroutine read_init_namelist

  !> Check the &INPUT values before any work starts. `source` names the file in
  !> the message; `need_polytrope` is true for a new run built from a polytrope.
  subroutine check_input(source, need_polytrope, ierr, errmsg)
    character(len=*), intent(in)  :: source
    logical,          intent(in)  :: need_polytrope
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    character(len=32) :: v1, v2
    ierr = 2
    if (tf <= 0) then
      write(v1, '(g0)') tf
      errmsg = trim(source)//': TF='//trim(v1)//' must be > 0'
    else if (need_polytrope .and. n_input < 1) then
      write(v1, '(i0)') n_input
      errmsg = trim(source)//': N='//trim(v1)//' must be >= 1'
    else if (nnopt < 1) then
      write(v1, '(i0)') nnopt
      errmsg = trim(source)//': NNOPT='//trim(v1)//' must be >= 1'
    else if (nnmax < 2) then
      write(v1, '(i0)') nnmax
      errmsg = trim(source)//': NNMAX='//trim(v1)//' must be >= 2'
    else if (nnopt >= nnmax) then
      write(v1, '(i0)') nnopt; write(v2, '(i0)') nnmax
      errmsg = trim(source)//': NNOPT='//trim(v1)//' must be < NNMAX='//trim(v2)
    else if (nav < 0 .or. nav > 3) then
      write(v1, '(i0)') nav
      errmsg = trim(source)//': NAV='//trim(v1)//' not one of 0, 1, 2, 3'
    else if (ngr < 0) then
      write(v1, '(i0)') ngr
      errmsg = trim(source)//': NGR='//trim(v1)//' must be >= 0'
    else if (nrelax < 0 .or. nrelax > 2) then
      write(v1, '(i0)') nrelax
      errmsg = trim(source)//': NRELAX='//trim(v1)//' not one of 0, 1, 2'
    else if (nrelax > 0 .and. trelax <= 0) then
      write(v1, '(g0)') trelax
      errmsg = trim(source)//': TRELAX='//trim(v1)//' must be > 0 when NRELAX > 0'
    else if (gam <= 1 .and. need_polytrope) then
      write(v1, '(g0)') gam
      errmsg = trim(source)//': GAM='//trim(v1)//' must be > 1 for a polytrope'
    else if (gam <= 1) then
      write(v1, '(g0)') gam
      errmsg = trim(source)//': GAM='//trim(v1)//' must be > 1'
    else if (need_polytrope .and. (amns <= 0 .or. rns <= 0)) then
      errmsg = trim(source)//': AMNS and RNS must be > 0'
    else if (ngr == 1 .and. xgrmax <= xgrmin) then
      errmsg = trim(source)//': XGRMAX must be > XGRMIN for NGR=1'
    else if (ngr == 1 .and. ygrmax <= ygrmin) then
      errmsg = trim(source)//': YGRMAX must be > YGRMIN for NGR=1'
    else if (ngr == 1 .and. zgrmax <= zgrmin) then
      errmsg = trim(source)//': ZGRMAX must be > ZGRMIN for NGR=1'
    else if (ngr > 0 .and. (ngrav < 8 .or. mod(ngrav, 2) /= 0)) then
      write(v1, '(i0)') ngrav
      errmsg = trim(source)//': NGRAV='//trim(v1)//' must be even and >= 8'
    else if (nitch < 1) then
      write(v1, '(i0)') nitch
      errmsg = trim(source)//': NITCH='//trim(v1)//' must be >= 1'
    else if (dumpbytes /= 4 .and. dumpbytes /= 8) then
      write(v1, '(i0)') dumpbytes
      errmsg = trim(source)//': DUMPBYTES='//trim(v1)//' not one of 4, 8'
    else if (checkmin < 0) then
      errmsg = trim(source)//': CHECKMIN must be >= 0'
    else if (ndensplot < 0) then
      errmsg = trim(source)//': NDENSPLOT must be >= 0'
    else if (gravself /= 0 .and. gravself /= 1) then
      write(v1, '(i0)') gravself
      errmsg = trim(source)//': GRAVSELF='//trim(v1)//' not one of 0, 1'
    else
      ierr = 0
      errmsg = ''
    end if
  end subroutine check_input

end module params
