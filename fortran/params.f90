!> params: the run-time parameters of a run.
!>
!> Holds the 32 variables of the legacy &INPUT namelist (spec §1.3), the INAME of
!> &INITT (spec §1.4) and the settings that StarCrash 1.0 fixed at compile time
!> (spec §1.5) and that are run-time choices here (NGRAV, NNMAX, NITCH, DUMPBYTES,
!> GRAVSELF, CHECKMIN, NDENSPLOT, and the Courant factor CN), read as optional extra
!> variables of &INPUT so that old files keep working, and the new choices (NKERNEL, NGRADH).
!> Their declarations, defaults, the namelist group and the
!> single-variable rules come from the one table python/starcrash/variables.py, which
!> meson turns into the includes input_table.inc, input_namelist.inc and input_procs.inc
!> at build time; the rules that involve several variables are the named CROSS_RULES of
!> that table, implemented in check_input (and in starcrash.inputs, with the same words).
!> The table also gives the names of the formulation (ngradh_names, kernel_names, nav_names:
!> formulation_text, printed by the run log) and the grad-h self count of each kernel
!> (gradh_self_count, cross rule nnopt_above_self_count).
module params
  use kinds, only: dp
  implicit none
  private

  ! --- &INPUT (spec §1.3, then the run-time settings of §1.5) and &INITT, with their defaults,
  ! and the table of their names, types and rules: generated from python/starcrash/variables.py
  include 'input_table.inc'

  !> .true. silences the per-call diagnostics of NENE/ADJUST/QGRAV (the Python driver's progress mode)
  logical,  public :: quiet = .false.

  ! --- fixed constants of the algorithm (spec Appendix A) ---
  real(dp), parameter, public :: tiny = 1.0e-10_dp  !< TSTEP acceleration floor
  real(dp), parameter, public :: rhotiny = 1.0e-10_dp
  integer,  parameter, public :: nrgrid = 10000     !< POLY table length used by the setups

  public :: read_input_namelist, check_input, formulation_text

contains

  include 'input_procs.inc'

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
    include 'input_namelist.inc'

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

  !> Check the &INPUT values before any work starts. `source` names the file in
  !> the message; `need_polytrope` is true for a new run (the rules marked new-run-only in
  !> the table: N, AMNS, RNS; and the particle count must fit in memory). The checks run
  !> in the table's order (input_check): a variable's rule, NAME@setup (its stricter rule
  !> for the setups named in the table, with a non-blank INAME read from sph.init), or a
  !> cross rule (cross_check). The messages are those of starcrash.inputs.validate, so that
  !> starcrash.x and `starcrash run` refuse the same files with the same line.
  subroutine check_input(source, need_polytrope, ierr, errmsg)
    use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
    use parallel, only: repr_real
    use text_case, only: upper, lower, istr
    character(len=*), intent(in)  :: source
    logical,          intent(in)  :: need_polytrope
    integer,          intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    integer :: k, iv, at
    real(dp) :: v
    character(len=3) :: code
    character(len=len(input_check)) :: chk

    ierr = 2
    errmsg = ''
    do k = 1, input_nvar
      if (input_type(k:k) /= 'R') cycle
      v = input_value(k)
      if (.not. ieee_is_finite(v)) then
        call bad(upper(trim(input_name(k)))//'='//repr_real(v)//' must be finite')
        return
      end if
    end do
    code = lower(adjustl(iname))
    do k = 1, input_ncheck
      chk = input_check(k)
      at = index(chk, '@')
      if (at > 0) then
        iv = var_index(chk(1:at-1))
        if (code == '   ' .or. index(input_setup_rule_for(iv), code) == 0) cycle
        call apply_rule(iv, input_setup_rule_op(iv), input_setup_rule_lo(iv), &
             input_setup_rule_hi(iv), trim(input_setup_rule_text(iv)), &
             " for INAME '"//code//"'")
      else
        iv = var_index(trim(chk))
        if (iv > 0) then
          if (input_new_run_only(iv) .and. .not. need_polytrope) cycle
          call apply_rule(iv, input_rule_op(iv), input_rule_lo(iv), input_rule_hi(iv), &
               trim(input_rule_text(iv)), trim(input_note(iv)))
        else
          call cross_check(trim(chk), source, need_polytrope, errmsg)
        end if
      end if
      if (len_trim(errmsg) > 0) return
    end do
    ierr = 0

  contains

    subroutine bad(text)
      character(len=*), intent(in) :: text
      errmsg = trim(source)//': '//text
    end subroutine bad

    !> One single-variable rule of the table (ops of variables.py: 1 '>', 2 '>=', 3 one of
    !> the values, 4 the interval (lo, hi], 5 even and >=).
    subroutine apply_rule(iv, op, lo, hi, text, suffix)
      integer, intent(in) :: iv, op
      real(dp), intent(in) :: lo, hi
      character(len=*), intent(in) :: text, suffix
      real(dp) :: x
      character(len=:), allocatable :: shown
      x = input_value(iv)
      if (input_type(iv:iv) == 'I') then
        shown = upper(trim(input_name(iv)))//'='//istr(nint(x))
      else
        shown = upper(trim(input_name(iv)))//'='//repr_real(x)
      end if
      select case (op)
      case (1)
        if (.not. x > lo) call bad(shown//' must be > '//text//suffix)
      case (2)
        if (.not. x >= lo) call bad(shown//' must be >= '//text//suffix)
      case (3)
        if (index(','//text//',', ','//istr(nint(x))//',') == 0) &
             call bad(shown//' not one of '//text//suffix)
      case (4)
        if (.not. (x > lo .and. x <= hi)) call bad(shown//' must be in '//text//suffix)
      case (5)
        if (x < lo .or. mod(nint(x), 2) /= 0) call bad(shown//' must be even and >= '// &
             text//suffix)
      end select
    end subroutine apply_rule

  end subroutine check_input

  !> The rules of variables.CROSS_RULES that check_input runs, by name (the same rules and
  !> words as starcrash.inputs._CROSS_CHECKS); errmsg stays blank when the rule holds.
  !> nnopt_below_restart_n, the last of that list, is checked by driver_start once the dump
  !> is read.
  subroutine cross_check(rule, source, need_polytrope, errmsg)
    use, intrinsic :: iso_fortran_env, only: int64
    use parallel, only: repr_real, mem_available_bytes, run_memory_bytes, format_gbytes
    use text_case, only: istr, lower
    character(len=*), intent(in) :: rule, source
    logical, intent(in) :: need_polytrope
    character(len=*), intent(inout) :: errmsg
    character(len=1), parameter :: ax(3) = ['X', 'Y', 'Z']
    real(dp) :: lo(3), hi(3), lim(3)
    integer :: k
    integer(int64) :: need, avail

    select case (rule)
    case ('nnopt_below_nnmax')
      if (nnopt >= nnmax) call bad('NNOPT='//istr(nnopt)//' must be < NNMAX='//istr(nnmax))
    case ('grid_box_ordered')
      lo = [xgrmin, ygrmin, zgrmin]
      hi = [xgrmax, ygrmax, zgrmax]
      do k = 1, 3
        if (ngr == 1 .and. .not. hi(k) > lo(k)) then
          call bad(ax(k)//'GRMAX='//repr_real(hi(k))//' must be > '//ax(k)//'GRMIN='// &
               repr_real(lo(k))//' for NGR=1')
          return
        end if
      end do
    case ('grid_limits_positive')
      lim = [xgrlim, ygrlim, zgrlim]
      if (ngr == 21 .or. (ngr >= 90 .and. ngr <= 99) .or. (ngr >= 290 .and. ngr <= 299) .or. &
           ngr == 398) then
        do k = 1, 3
          if (.not. lim(k) > 0) then
            call bad(ax(k)//'GRLIM='//repr_real(lim(k))//' must be > 0 for NGR='//istr(ngr))
            return
          end if
        end do
      end if
    case ('hmax_not_below_hmin')
      if (hmin > 0 .and. hmax > 0 .and. hmax < hmin) &
           call bad('HMAX='//repr_real(hmax)//' must be >= HMIN='//repr_real(hmin)// &
           ' (or <= 0 to switch the clamp off)')
    case ('trelax_when_relaxing')
      if (nrelax >= 1 .and. .not. trelax > 0) &
           call bad('TRELAX='//repr_real(trelax)//' must be > 0 when NRELAX='//istr(nrelax))
    case ('nnopt_above_self_count')
      ! NGRADH = 1 solves h for the kernel-weighted neighbour number (4 pi/3)(2h)^3 n, to which
      ! the particle itself adds (32 pi/3) w(0) at any h (GRADH_SELF_COUNT of the input table):
      ! a smaller NNOPT has no solution
      if (ngradh == 1 .and. nkernel >= lbound(gradh_self_count, 1) .and. &
           nkernel <= ubound(gradh_self_count, 1)) then
        if (.not. real(nnopt, dp) > gradh_self_count(nkernel)) &
             call bad('NNOPT='//istr(nnopt)//' must be > '//trim(gradh_self_text(nkernel))// &
             ' for NGRADH=1 with NKERNEL='//istr(nkernel)//' ('//trim(kernel_names(nkernel))// &
             '): the particle alone adds (32 pi/3) w(0) = '//trim(gradh_self_text(nkernel))// &
             ' to the neighbour number (4 pi/3)(2h)^3 n that h is solved for')
      end if
    case ('nintvar_needs_gradh')
      if (nintvar == 2 .and. ngradh /= 1) call bad('NINTVAR='//istr(nintvar)// &
           ' needs NGRADH=1 (the energy equation of the variational formulation); NGRADH='// &
           istr(ngradh))
    case ('neos_needs_nintvar')
      if (neos == 1 .and. nintvar /= 2) call bad('NEOS='//istr(neos)//' needs NINTVAR=2 '// &
           '(gas + radiation has no entropic variable A with P = A rho^GAM); NINTVAR='// &
           istr(nintvar))
    case ('hco_with_mco')
      if (mco > 0 .and. .not. hco > 0) call bad('HCO='//repr_real(hco)//' must be > 0 when '// &
           'MCO='//repr_real(mco)//" (the core's softening length)")
    case ('mco_needs_gradh')
      if (mco > 0 .and. (ngradh /= 1 .or. ngr <= 0)) call bad('MCO='//repr_real(mco)// &
           ' needs NGRADH=1 and NGR > 0 (the point masses move with the kick-drift-kick of '// &
           'NGRADH=1 and act by gravity); NGRADH='//istr(ngradh)//', NGR='//istr(ngr))
    case ('encounter_orbit')
      call encounter_orbit()
    case ('memory')
      ! every rank holds all particles: a new run has at least N/4 of them
      avail = mem_available_bytes()
      if (avail <= 0) return
      if (need_polytrope) then
        need = run_memory_bytes(int(n_input / 4, int64), nnopt, ngrav, ngr > 0)
        if (need > avail) call bad('N='//istr(n_input)//' needs at least '// &
             format_gbytes(need)//' of memory per MPI rank (with NNOPT='//istr(nnopt)// &
             ', NGRAV='//istr(ngrav)//'), only '//format_gbytes(avail)// &
             ' is available (MemAvailable)')
      else if (ngr > 0) then
        need = run_memory_bytes(0_int64, nnopt, ngrav, .true.)
        if (need > avail) call bad('NGRAV='//istr(ngrav)//' needs at least '// &
             format_gbytes(need)//' of memory per MPI rank for the gravity grid, only '// &
             format_gbytes(avail)//' is available (MemAvailable)')
      end if
    case default
      error stop 'params.cross_check: no code for a check of the table'
    end select

  contains

    subroutine bad(text)
      character(len=*), intent(in) :: text
      errmsg = trim(source)//': '//text
    end subroutine bad

    !> RP > 0; StarCrash 1.0's hyperbola (E0 < 0) needs SEP0 > 0 and VPEAK > 0 (the words of
    !> the setup rules it replaces); the Kepler orbit of RP and E0 (E0 >= 0) fixes the speed
    !> at infinity, so VPEAK stays 0 (SEP0 = 0 lets the setup choose the start).
    subroutine encounter_orbit()
      character(len=3) :: code
      character(len=:), allocatable :: where
      code = lower(adjustl(iname))
      if (code /= 'hy1' .and. code /= 'hyq') return
      where = " for INAME '"//code//"'"
      if (e0 < 0 .and. .not. sep0 > 0) then
        call bad('SEP0='//repr_real(sep0)//' must be > 0'//where)
      else if (.not. rp > 0) then
        call bad('RP='//repr_real(rp)//' must be > 0'//where)
      else if (e0 < 0 .and. .not. vpeak > 0) then
        call bad('VPEAK='//repr_real(vpeak)//' must be > 0'//where)
      else if (e0 >= 0 .and. vpeak /= 0) then
        call bad('VPEAK='//repr_real(vpeak)//' must be 0'//where//' with E0='// &
             repr_real(e0)//' (RP and E0 fix the orbit and its speed at infinity)')
      end if
    end subroutine encounter_orbit

  end subroutine cross_check

  !> The formulation of the run in words, the text of starcrash.variables.formulation: NGRADH,
  !> NKERNEL and NAV by their names in the table, e.g. 'variational grad-h SPH (NGRADH=1),
  !> Wendland C4 kernel (NKERNEL=2), Cullen-Dehnen AV switch (NAV=4)'; a value outside the
  !> table reads 'unknown'.
  function formulation_text() result(s)
    use text_case, only: istr
    character(len=:), allocatable :: s
    s = named(ngradh, ngradh_names, '')//' (NGRADH='//istr(ngradh)//'), '// &
         named(nkernel, kernel_names, ' kernel')//' (NKERNEL='//istr(nkernel)//'), '// &
         named(nav, nav_names, '')//' (NAV='//istr(nav)//')'
  contains
    function named(k, names, suffix) result(w)
      integer, intent(in) :: k
      character(len=*), intent(in) :: names(0:), suffix
      character(len=:), allocatable :: w
      if (k < 0 .or. k > ubound(names, 1)) then
        w = 'unknown'
      else
        w = trim(names(k))//suffix
      end if
    end function named
  end function formulation_text

  !> The index of variable `name` (lower case) in input_name, 0 if there is none.
  pure integer function var_index(name) result(k)
    character(len=*), intent(in) :: name
    do k = 1, input_nvar
      if (trim(input_name(k)) == name) return
    end do
    k = 0
  end function var_index

end module params
