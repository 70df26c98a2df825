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
    call open_namelist_file(filename, unit, ierr, errmsg)
    if (ierr /= 0) return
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

  !> Open `filename` for reading; ierr = 1 and a one-line message naming it if it cannot be.
  subroutine open_namelist_file(filename, unit, ierr, errmsg)
    character(len=*), intent(in)  :: filename
    integer,          intent(out) :: unit, ierr
    character(len=*), intent(out) :: errmsg
    integer :: ios
    character(len=256) :: iom
    errmsg = ''
    ierr = 0
    open(newunit=unit, file=filename, status='old', action='read', iostat=ios, iomsg=iom)
    if (ios /= 0) then
      ierr = 1
      errmsg = trim(filename)//': cannot open: '//trim(iom)
    end if
  end subroutine open_namelist_file

  !> Read &INITT (INAME) from `filename`.
  subroutine read_init_namelist(filename, ierr, errmsg)
    character(len=*), intent(in)  :: filename
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer :: unit, ios
    character(len=256) :: iom
    namelist /initt/ iname
    errmsg = ''
    call open_namelist_file(filename, unit, ierr, errmsg)
    if (ierr /= 0) return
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
  !> the message; `need_polytrope` is true for a new run (N, AMNS, RNS are used and the
  !> particle count must fit in memory). The rules, their order and the messages are
  !> those of the Python package (starcrash.inputs.validate), so that starcrash.x and
  !> `starcrash run` refuse the same files with the same line; with a non-blank INAME
  !> (read from sph.init) the setup-specific rules are applied too.
  subroutine check_input(source, need_polytrope, ierr, errmsg)
    use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
    use, intrinsic :: iso_fortran_env, only: int64
    use parallel, only: repr_real, mem_available_bytes, run_memory_bytes, format_gbytes
    character(len=*), intent(in)  :: source
    logical,          intent(in)  :: need_polytrope
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer, parameter :: nreal = 27
    character(len=8), parameter :: rname(nreal) = [character(len=8) :: 'TF', 'DTOUT', 'GAM', &
         'ALPHA', 'BETA', 'ETA2', 'XGRMIN', 'XGRMAX', 'YGRMIN', 'YGRMAX', 'ZGRMIN', 'ZGRMAX', &
         'XGRLIM', 'YGRLIM', 'ZGRLIM', 'HMIN', 'HMAX', 'TRELAX', 'SEP0', 'QDAR', 'AMNS', 'RNS', &
         'RP', 'VPEAK', 'TRELOFF', 'SOL', 'CHECKMIN']
    real(dp) :: rval(nreal), lo(3), hi(3), lim(3)
    character(len=1), parameter :: ax(3) = ['X', 'Y', 'Z']
    integer :: k
    integer(int64) :: need, avail
    character(len=3) :: code

    ierr = 2
    errmsg = ''
    rval = [tf, dtout, gam, alpha, beta, eta2, xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, &
         xgrlim, ygrlim, zgrlim, hmin, hmax, trelax, sep0, qdar, amns, rns, rp, vpeak, treloff, &
         sol, checkmin]
    do k = 1, nreal
      if (.not. ieee_is_finite(rval(k))) then
        call bad(trim(rname(k))//'='//repr_real(rval(k))//' must be finite')
        return
      end if
    end do
    if (.not. tf > 0) then
      call bad('TF='//repr_real(tf)//' must be > 0')
    else if (.not. gam > 1) then
      call bad('GAM='//repr_real(gam)//' must be > 1')
    else if (need_polytrope .and. n_input < 1) then
      call bad('N='//istr(n_input)//' must be >= 1')
    else if (nnmax < 3) then
      call bad('NNMAX='//istr(nnmax)//' must be >= 3')
    else if (nnopt < 2) then
      call bad('NNOPT='//istr(nnopt)//' must be >= 2 (the particle itself is counted)')
    else if (nnopt >= nnmax) then
      call bad('NNOPT='//istr(nnopt)//' must be < NNMAX='//istr(nnmax))
    else if (nav < 0 .or. nav > 3) then
      call bad('NAV='//istr(nav)//' not one of 0,1,2,3')
    else if (alpha < 0) then
      call bad('ALPHA='//repr_real(alpha)//' must be >= 0')
    else if (beta < 0) then
      call bad('BETA='//repr_real(beta)//' must be >= 0')
    else if (eta2 < 0) then
      call bad('ETA2='//repr_real(eta2)//' must be >= 0')
    else if (ngr < 0) then
      call bad('NGR='//istr(ngr)//' must be >= 0 (0, 1, 2, 21, 90-99, 290-299, 398; other '// &
           'values > 1 behave like 2)')
    end if
    if (len_trim(errmsg) > 0) return
    lo = [xgrmin, ygrmin, zgrmin]
    hi = [xgrmax, ygrmax, zgrmax]
    lim = [xgrlim, ygrlim, zgrlim]
    do k = 1, 3
      if (ngr == 1 .and. .not. hi(k) > lo(k)) then
        call bad(ax(k)//'GRMAX='//repr_real(hi(k))//' must be > '//ax(k)//'GRMIN='// &
             repr_real(lo(k))//' for NGR=1')
        return
      end if
    end do
    if (ngr == 21 .or. (ngr >= 90 .and. ngr <= 99) .or. (ngr >= 290 .and. ngr <= 299) .or. &
         ngr == 398) then
      do k = 1, 3
        if (.not. lim(k) > 0) then
          call bad(ax(k)//'GRLIM='//repr_real(lim(k))//' must be > 0 for NGR='//istr(ngr))
          return
        end if
      end do
    end if
    if (hmin > 0 .and. hmax > 0 .and. hmax < hmin) then
      call bad('HMAX='//repr_real(hmax)//' must be >= HMIN='//repr_real(hmin)// &
           ' (or <= 0 to switch the clamp off)')
    else if (nrelax < 0 .or. nrelax > 2) then
      call bad('NRELAX='//istr(nrelax)//' not one of 0,1,2')
    else if (nrelax >= 1 .and. .not. trelax > 0) then
      call bad('TRELAX='//repr_real(trelax)//' must be > 0 when NRELAX='//istr(nrelax))
    else if (sep0 < 0) then
      call bad('SEP0='//repr_real(sep0)//' must be >= 0')
    else if (rp < 0) then
      call bad('RP='//repr_real(rp)//' must be >= 0')
    else if (vpeak < 0) then
      call bad('VPEAK='//repr_real(vpeak)//' must be >= 0')
    else if (need_polytrope .and. .not. amns > 0) then
      call bad('AMNS='//repr_real(amns)//' must be > 0')
    else if (need_polytrope .and. .not. rns > 0) then
      call bad('RNS='//repr_real(rns)//' must be > 0')
    else if (ngravrad /= 0 .and. ngravrad /= 1) then
      call bad('NGRAVRAD='//istr(ngravrad)//' not one of 0,1')
    else if (.not. sol > 0) then
      call bad('SOL='//repr_real(sol)//' must be > 0')
    else if (ngrav < 8 .or. mod(ngrav, 2) /= 0) then
      call bad('NGRAV='//istr(ngrav)//' must be even and >= 8')
    else if (nitch < 1) then
      call bad('NITCH='//istr(nitch)//' must be >= 1')
    else if (dumpbytes /= 4 .and. dumpbytes /= 8) then
      call bad('DUMPBYTES='//istr(dumpbytes)//' not one of 4,8')
    else if (gravself /= 0 .and. gravself /= 1) then
      call bad('GRAVSELF='//istr(gravself)//' not one of 0,1')
    else if (checkmin < 0) then
      call bad('CHECKMIN='//repr_real(checkmin)//' must be >= 0')
    else if (ndensplot < 0) then
      call bad('NDENSPLOT='//istr(ndensplot)//' must be >= 0')
    end if
    if (len_trim(errmsg) > 0) return

    ! Memory (every rank holds all particles): a new run has at least N/4 of them.
    avail = mem_available_bytes()
    if (avail > 0) then
      if (need_polytrope) then
        need = run_memory_bytes(int(n_input / 4, int64), nnopt, ngrav, ngr > 0)
        if (need > avail) then
          call bad('N='//istr(n_input)//' needs at least '//format_gbytes(need)// &
               ' of memory per MPI rank (with NNOPT='//istr(nnopt)//', NGRAV='//istr(ngrav)// &
               '), only '//format_gbytes(avail)//' is available (MemAvailable)')
          return
        end if
      else if (ngr > 0) then
        need = run_memory_bytes(0_int64, nnopt, ngrav, .true.)
        if (need > avail) then
          call bad('NGRAV='//istr(ngrav)//' needs at least '//format_gbytes(need)// &
               ' of memory per MPI rank for the gravity grid, only '//format_gbytes(avail)// &
               ' is available (MemAvailable)')
          return
        end if
      end if
    end if

    ! Setup-specific rules (INAME from sph.init; blank when the caller has none).
    code = lower3(adjustl(iname))
    select case (code)
    case ('2cs', '2cm', '2cr', '2qs', '2qm', '2qr', '2i1', '2iq', 'hy1', 'hyq')
      if (.not. sep0 > 0) then
        call bad('SEP0='//repr_real(sep0)//" must be > 0 for INAME '"//code//"'")
        return
      end if
    end select
    select case (code)
    case ('2qs', '2qm', '2qr')
      if (.not. (qdar > 0 .and. qdar <= 1)) then
        call bad('QDAR='//repr_real(qdar)//" must be in (0, 1] for INAME '"//code//"'")
      else if (gam < 4.0_dp / 3.0_dp) then
        call bad('GAM='//repr_real(gam)//" must be >= 4/3 for INAME '"//code//"'")
      end if
    case ('hy1', 'hyq')
      if (.not. rp > 0) then
        call bad('RP='//repr_real(rp)//" must be > 0 for INAME '"//code//"'")
      else if (.not. vpeak > 0) then
        call bad('VPEAK='//repr_real(vpeak)//" must be > 0 for INAME '"//code//"'")
      end if
    end select
    if (len_trim(errmsg) > 0) return
    ierr = 0

  contains

    subroutine bad(text)
      character(len=*), intent(in) :: text
      errmsg = trim(source)//': '//text
    end subroutine bad

    function istr(i) result(t)
      integer, intent(in) :: i
      character(len=:), allocatable :: t
      character(len=16) :: buf
      write(buf, '(i0)') i
      t = trim(buf)
    end function istr

    pure function lower3(c) result(l)
      character(len=*), intent(in) :: c
      character(len=3) :: l
      integer :: j, ic
      l = c
      do j = 1, 3
        ic = iachar(l(j:j))
        if (ic >= iachar('A') .and. ic <= iachar('Z')) l(j:j) = achar(ic + 32)
      end do
    end function lower3

  end subroutine check_input

end module params
