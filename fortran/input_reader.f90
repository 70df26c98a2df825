!> input_reader: how starcrash.x reads and checks sph.input, sph.init and the files a
!> setup reads, before gfortran's own namelist read (params.read_input_namelist) and
!> before any work starts.
!>
!> gfortran's namelist read refuses unknown variables and wrong types, but its
!> messages name neither the variable nor the value ("Cannot match namelist object
!> name .5" for N=2.5). These routines read the flat namelists of StarCrash with
!> exactly the rules of the Python package (starcrash.inputs.read_namelist_file,
!> read_input, read_init, check_setup_files), so that starcrash.x and `starcrash run`
!> refuse the same files with the same one-line message naming the file, the
!> variable and the allowed values (README, "Differences from StarCrash 1.0"):
!>   &INPUT / $INPUT, items NAME= value separated by commas or blanks, '!' comments,
!>   terminated by '/', &END or $END; a value is an integer, a real (E or D exponent,
!>   NaN, Inf), a logical (T, F, .TRUE., ...), or a character string (quoted, or any
!>   other word); r*c repeats c r times; 'X= ,' is a null value; a variable may be given
!>   only once.
!> The variables, their types, which are required and the known INAMEs are the table of
!> module params (generated from python/starcrash/variables.py); the value rules are
!> params.check_input. Spec §1.3, §1.4, §9.7-9.11 (which setups read pos.sph, pos2.sph,
!> axes1.sph, axes2.sph).
module input_reader
  use, intrinsic :: iso_fortran_env, only: int64
  use, intrinsic :: ieee_arithmetic, only: ieee_value, ieee_quiet_nan, ieee_positive_inf, &
       ieee_negative_inf, ieee_is_finite
  use kinds, only: dp
  use parallel, only: repr_real
  use text_case, only: upper, lower, istr
  use params, only: input_nvar, input_name, input_type, input_required, known_inames
  implicit none
  private

  public :: lint_input, lint_init, check_setup_files

  !> token kinds of the lexer
  integer, parameter :: k_word = 1, k_str = 2, k_eq = 3, k_comma = 4
  !> value items: a null, an unquoted word, a quoted string
  integer, parameter :: it_null = 0, it_word = 1, it_str = 2
  !> what a value is (inputs._word_value)
  integer, parameter :: v_null = 0, v_int = 1, v_real = 2, v_logical = 3, v_str = 4

  character(len=*), parameter :: eof_msg = &
       'malformed namelist file: End-of-file reached before end of namelist.'

  type :: token
    integer :: kind = 0
    character(len=:), allocatable :: text
  end type token

  type :: value_item
    integer :: kind = it_null
    character(len=:), allocatable :: text   !< the word or the string (quotes removed)
  end type value_item

  type :: assignment
    character(len=:), allocatable :: name    !< lower case
    type(value_item), allocatable :: items(:)
  end type assignment

contains

  ! ------------------------------------------------------------------------------------------
  ! Public checks
  ! ------------------------------------------------------------------------------------------

  !> sph.input: syntax, unknown variables, required variables, types (one value, an
  !> integer where needed, 32-bit range, a number where a real is needed).
  subroutine lint_input(path, ierr, msg)
    character(len=*), intent(in) :: path
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    type(assignment), allocatable :: asg(:)
    integer :: k, iv, nmiss
    character(len=64) :: missing
    ierr = 0
    msg = ''
    call parse_group(path, 'input', asg, ierr, msg)
    if (ierr /= 0) return
    do k = 1, size(asg)
      if (findloc_name(asg(k)%name) == 0) then
        call fail("unknown variable '"//upper(asg(k)%name)//"'")
        return
      end if
    end do
    missing = ''
    nmiss = 0
    do iv = 1, input_nvar
      if (.not. input_required(iv)) cycle
      if (.not. has_value(asg, trim(input_name(iv)))) then
        nmiss = nmiss + 1
        if (nmiss > 1) missing = trim(missing)//', '
        missing = trim(missing)//upper(trim(input_name(iv)))
      end if
    end do
    if (nmiss == 1) then
      call fail('missing required variable '//trim(missing))
      return
    else if (nmiss > 1) then
      call fail('missing required variables '//trim(missing))
      return
    end if
    ! every type first, then every real's finiteness: the order of starcrash.inputs
    ! (read_input's conversion, then validate), so that a file with both problems gets the
    ! same first message from both
    do iv = 1, input_nvar
      k = find_assignment(asg, trim(input_name(iv)))
      if (k == 0) cycle
      if (.not. non_null(asg(k))) cycle
      call check_type(asg(k), input_type(iv:iv))
      if (ierr /= 0) return
    end do
    do iv = 1, input_nvar
      if (input_type(iv:iv) /= 'R') cycle
      k = find_assignment(asg, trim(input_name(iv)))
      if (k == 0) cycle
      if (.not. non_null(asg(k))) cycle
      ! gfortran stops on an overflowing real; Python reads inf and validate refuses it
      if (classify(asg(k)%items(1)) == v_real) then
        if (.not. ieee_is_finite(word_real(asg(k)%items(1)%text))) then
          call fail(upper(asg(k)%name)//'='//show(asg(k)%items(1))//' must be finite')
          return
        end if
      end if
    end do

  contains

    subroutine fail(text)
      character(len=*), intent(in) :: text
      ierr = 2
      msg = trim(path)//': '//text
    end subroutine fail

    !> The type rules of starcrash.inputs._convert (kind: 'I', 'R' or 'S', input_type).
    subroutine check_type(as, kind)
      type(assignment), intent(in) :: as
      character(len=1), intent(in) :: kind
      integer :: vk
      character(len=:), allocatable :: label
      label = upper(as%name)
      if (size(as%items) > 1) then
        call fail(label//'='//show_list(as%items)//' must be a single value')
        return
      end if
      vk = classify(as%items(1))
      if (kind == 'S') then
        if (vk /= v_str) call fail(label//'='//show(as%items(1))//' must be a character string')
      else if (kind == 'I') then
        if (vk /= v_int) then
          call fail(label//'='//show(as%items(1))//' must be an integer')
        else if (.not. fits_int32(as%items(1)%text)) then
          call fail(label//'='//show(as%items(1))//' does not fit a 32-bit integer '// &
               '(-2147483648..2147483647)')
        end if
      else if (vk /= v_int .and. vk /= v_real) then
        call fail(label//'='//show(as%items(1))//' must be a real number')
      end if
    end subroutine check_type

  end subroutine lint_input

  !> sph.init: &INITT with only INAME, one character value, a known code. Returns the
  !> code lower-cased and stripped (starcrash.inputs.read_init / validate_iname).
  subroutine lint_init(path, code, ierr, msg)
    character(len=*), intent(in) :: path
    character(len=3), intent(out) :: code
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    type(assignment), allocatable :: asg(:)
    character(len=:), allocatable :: c, known
    integer :: k
    ierr = 0
    msg = ''
    code = '   '
    call parse_group(path, 'initt', asg, ierr, msg)
    if (ierr /= 0) return
    do k = 1, size(asg)
      if (asg(k)%name /= 'iname') then
        call fail("unknown variable '"//upper(asg(k)%name)//"' in &INITT (only INAME)")
        return
      end if
    end do
    k = find_assignment(asg, 'iname')
    if (k == 0) then
      call fail('missing required variable INAME')
      return
    end if
    if (.not. non_null(asg(k))) then
      call fail('missing required variable INAME')
      return
    end if
    if (size(asg(k)%items) > 1) then
      call fail('INAME='//show_list(asg(k)%items)//' must be a single value')
      return
    end if
    if (classify(asg(k)%items(1)) /= v_str) then
      call fail('INAME='//show(asg(k)%items(1))//' must be a character string')
      return
    end if
    c = lower(trim(adjustl(asg(k)%items(1)%text)))
    if (len(c) /= 3 .or. .not. any(known_inames == c)) then
      known = known_inames(1)
      do k = 2, size(known_inames)
        known = known//', '//known_inames(k)
      end do
      call fail('unknown INAME '//py_str(c)//' (known: '//known//')')
      return
    end if
    code = c

  contains

    subroutine fail(text)
      character(len=*), intent(in) :: text
      ierr = 2
      msg = trim(path)//': '//text
    end subroutine fail

  end subroutine lint_init

  !> The files setup `code` reads from the run folder (starcrash.inputs.SETUP_FILES and
  !> check_setup_files): present, pos files well formed with a particle count that
  !> matches their lines (§9.11), axes files starting with three positive ratios (§9.9).
  subroutine check_setup_files(code, init_name, ierr, msg)
    character(len=3), intent(in) :: code
    character(len=*), intent(in) :: init_name
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    character(len=9) :: files(4)
    integer :: nf, k
    logical :: exists
    ierr = 0
    msg = ''
    files = ''
    select case (code)
    case ('2cr', 'hy1')
      nf = 1; files(1) = 'pos.sph'
    case ('2qr', 'hyq')
      nf = 2; files(1:2) = [character(len=9) :: 'pos.sph', 'pos2.sph']
    case ('2i1')
      nf = 2; files(1:2) = [character(len=9) :: 'pos.sph', 'axes1.sph']
    case ('2iq')
      nf = 4; files = [character(len=9) :: 'pos.sph', 'pos2.sph', 'axes1.sph', 'axes2.sph']
    case default
      nf = 0
    end select
    do k = 1, nf
      inquire(file=trim(files(k)), exist=exists)
      if (.not. exists) then
        ierr = 2
        msg = trim(files(k))//": not found (needed by INAME '"//code//"' in "//init_name//')'
        return
      end if
      if (files(k)(1:3) == 'pos') then
        call check_pos(trim(files(k)), ierr, msg)
      else
        call check_axes(trim(files(k)), ierr, msg)
      end if
      if (ierr /= 0) return
    end do
  end subroutine check_setup_files

  ! ------------------------------------------------------------------------------------------
  ! pos.sph and axes files (the rules of starcrash.io.read_pos and inputs._check_axes)
  ! ------------------------------------------------------------------------------------------

  subroutine check_pos(path, ierr, msg)
    character(len=*), intent(in) :: path
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    character(len=:), allocatable :: text, head, line
    character(len=64), allocatable :: toks(:)
    integer :: p0, p1, q0, nlines, nlast, k, ios, lineno, j
    integer(int64) :: n, nnopt
    real(dp) :: r
    character(len=6), parameter :: hname(4) = ['HMIN  ', 'HMAX  ', 'GAM   ', 'TRELAX']

    ierr = 0
    msg = ''
    call read_text(path, text, ierr, msg)
    if (ierr /= 0) return
    call next_line(text, 1, p0, p1)
    head = text(1:p1)
    if (len_trim(head) == 0) then
      call fail('empty file or blank header line (expected N, NNOPT, HMIN, HMAX, GAM, TRELAX)')
      return
    end if
    if (len(head) == 12 + 4 * 15) then
      allocate(toks(6))
      toks(1) = head(1:6); toks(2) = head(7:12)
      do k = 1, 4
        toks(2 + k) = head(13 + 15 * (k - 1):27 + 15 * (k - 1))
      end do
    else
      call split_ws(head, toks)
    end if
    if (size(toks) /= 6) then
      call fail('line 1: found '//istr(size(toks))//' header values, expected 6 (N, NNOPT, '// &
           'HMIN, HMAX, GAM, TRELAX)')
      return
    end if
    if (.not. (is_int_word(trim(adjustl(toks(1)))) .and. is_int_word(trim(adjustl(toks(2)))))) &
         then
      call fail("line 1: N and NNOPT must be integers, found '"//trim(adjustl(toks(1)))// &
           "' and '"//trim(adjustl(toks(2)))//"'")
      return
    end if
    read(toks(1), *, iostat=ios) n
    if (ios /= 0) n = huge(n)
    read(toks(2), *, iostat=ios) nnopt
    do k = 1, 4
      read(toks(2 + k), *, iostat=ios) r
      if (ios /= 0 .or. len_trim(toks(2 + k)) == 0) then
        call fail('line 1: cannot read '//trim(hname(k))//" from '"//trim(adjustl(toks(2 + k)))//"'")
        return
      end if
    end do
    if (n < 1) then
      call fail('header N='//istr(int(n))//' must be >= 1')
      return
    end if
    ! particle lines: everything after the header, trailing blank lines dropped
    nlines = 0
    nlast = 0
    p0 = p1 + 2
    lineno = 1
    do while (p0 <= len(text))
      q0 = p0
      call next_line(text, q0, p0, p1)
      lineno = lineno + 1
      nlines = nlines + 1
      if (len_trim(text(p0:p1)) > 0) nlast = nlines
      p0 = p1 + 2
    end do
    ! second pass: the lines up to the last non-blank one must hold 7 numbers
    p0 = len(head) + 2
    do lineno = 2, nlast + 1
      q0 = p0
      call next_line(text, q0, p0, p1)
      line = text(p0:p1)
      if (len(line) == 7 * 15) then
        if (allocated(toks)) deallocate(toks)
        allocate(toks(7))
        do j = 1, 7
          toks(j) = line(15 * (j - 1) + 1:15 * j)
        end do
      else
        call split_ws(line, toks)
      end if
      if (size(toks) /= 7) then
        call fail('line '//istr(lineno)//': found '//istr(size(toks))//' values, expected 7')
        return
      end if
      do j = 1, 7
        read(toks(j), *, iostat=ios) r
        if (ios /= 0 .or. len_trim(toks(j)) == 0) then
          call fail('line '//istr(lineno)//', column '//istr(j)//": cannot read '"// &
               trim(adjustl(toks(j)))//"' as a number")
          return
        end if
      end do
      p0 = p1 + 2
    end do
    if (nlast /= n) then
      write(msg, '(a,a,i0,a,i0,a)') path, ': header N=', n, ' but ', nlast, ' particle lines follow'
      ierr = 2
      return
    end if

  contains

    subroutine fail(t)
      character(len=*), intent(in) :: t
      ierr = 2
      msg = path//': '//t
    end subroutine fail

  end subroutine check_pos

  subroutine check_axes(path, ierr, msg)
    character(len=*), intent(in) :: path
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    character(len=:), allocatable :: text
    character(len=64), allocatable :: toks(:)
    integer :: p0, p1, k, ios
    real(dp) :: v(3)
    call read_text(path, text, ierr, msg)
    if (ierr /= 0) return
    call next_line(text, 1, p0, p1)
    call split_ws(text(1:p1), toks)
    ios = 0
    if (size(toks) == 3) then
      do k = 1, 3
        if (is_real_word(trim(toks(k))) .or. is_int_word(trim(toks(k))) .or. &
             is_nonfinite_word(trim(toks(k)))) then
          v(k) = word_real(trim(toks(k)))
        else
          ios = 1
        end if
      end do
    end if
    if (size(toks) /= 3 .or. ios /= 0) then
      ierr = 2
      msg = path//': line 1 must hold three axis ratios a1 a2 a3'
    else if (.not. all(ieee_is_finite(v) .and. v > 0)) then
      ierr = 2
      msg = path//': the axis ratios must be finite and > 0'
    end if
  end subroutine check_axes

  ! ------------------------------------------------------------------------------------------
  ! Reading and tokenising a namelist group
  ! ------------------------------------------------------------------------------------------

  !> The whole file as one string; the message of Python's open() when it cannot be read.
  subroutine read_text(path, text, ierr, msg)
    character(len=*), intent(in) :: path
    character(len=:), allocatable, intent(out) :: text
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    logical :: exists
    integer :: unit, ios, k
    integer(int64) :: fsize
    character(len=256) :: iom
    ierr = 0
    msg = ''
    inquire(file=path, exist=exists)
    if (.not. exists) then
      ierr = 1
      msg = path//': cannot read: No such file or directory'
      return
    end if
    open(newunit=unit, file=path, access='stream', form='unformatted', status='old', &
         action='read', iostat=ios, iomsg=iom)
    if (ios /= 0) then
      ierr = 1
      k = index(iom, ': ', back=.true.)
      msg = path//': cannot read: '//trim(iom(k+2:))
      return
    end if
    inquire(unit=unit, size=fsize)
    allocate(character(len=max(fsize, 0_int64)) :: text)
    if (fsize > 0) read(unit, iostat=ios, iomsg=iom) text
    close(unit)
    if (ios /= 0) then
      ierr = 1
      msg = path//': cannot read: '//trim(iom)
    end if
  end subroutine read_text

  !> The line starting at p: p0 = p, p1 = its last character (without LF and a CR).
  subroutine next_line(text, p, p0, p1)
    character(len=*), intent(in) :: text
    integer, intent(in) :: p
    integer, intent(out) :: p0, p1
    integer :: k
    p0 = p
    k = index(text(p:), achar(10))
    if (k == 0) then
      p1 = len(text)
    else
      p1 = p + k - 2
    end if
    if (p1 >= p0) then
      if (text(p1:p1) == achar(13)) p1 = p1 - 1
    end if
  end subroutine next_line

  !> Find the group, tokenise its body and group the tokens into assignments.
  subroutine parse_group(path, group, asg, ierr, msg)
    character(len=*), intent(in) :: path, group
    type(assignment), allocatable, intent(out) :: asg(:)
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg
    character(len=:), allocatable :: text, low
    type(token), allocatable :: toks(:)
    integer :: start, i, g, nt, k, na, cur
    character(len=5) :: prev
    logical :: found, is_name

    allocate(asg(0))
    call read_text(path, text, ierr, msg)
    if (ierr /= 0) return
    low = lower(text)
    g = len(group)
    start = 0
    do i = 1, len(text) - g
      if (low(i:i) /= '&' .and. low(i:i) /= '$') cycle
      if (low(i+1:i+g) /= group) cycle
      if (i + g + 1 <= len(text)) then
        if (is_ident_char(low(i+g+1:i+g+1))) cycle
      end if
      start = i + g + 1
      exit
    end do
    if (start == 0) then
      ierr = 2
      msg = path//': no &'//upper(group)//' namelist group found'
      return
    end if
    call lex(text, start, toks, nt, found)
    if (.not. found) then
      ierr = 2
      msg = path//': '//eof_msg
      return
    end if

    na = 0
    cur = 0
    prev = 'eq'
    do k = 1, nt
      is_name = .false.
      if (toks(k)%kind == k_word .and. k < nt) is_name = (toks(k+1)%kind == k_eq)
      if (is_name) then
        if (.not. is_identifier(toks(k)%text)) then
          call fail('malformed namelist file: '//py_str(toks(k)%text)//' is not a variable name')
          return
        end if
        do i = 1, na
          if (asg(i)%name == lower(toks(k)%text)) then
            call fail(upper(asg(i)%name)//' is given more than once')
            return
          end if
        end do
        call append_assignment(lower(toks(k)%text))
        cur = na
      else if (toks(k)%kind == k_eq) then
        if (prev /= 'word') then
          if (cur > 0) then
            call fail("malformed namelist file: misplaced '=' in the value of "// &
                 upper(asg(cur)%name))
          else
            call fail("malformed namelist file: misplaced '=' before the first variable")
          end if
          return
        end if
      else if (cur == 0) then
        call fail('malformed namelist file: '//py_str(toks(k)%text)//' before the first '// &
             'variable name')
        return
      else if (toks(k)%kind == k_comma) then
        if (prev == 'comma' .or. prev == 'eq') call append_item(cur, it_null, '')
      else if (toks(k)%kind == k_str) then
        call append_item(cur, it_str, toks(k)%text)
      else
        call add_word(cur, toks(k)%text)
      end if
      if (is_name) then
        prev = 'word'
      else
        select case (toks(k)%kind)
        case (k_word); prev = 'word'
        case (k_str); prev = 'str'
        case (k_eq); prev = 'eq'
        case default; prev = 'comma'
        end select
      end if
    end do

  contains

    subroutine fail(t)
      character(len=*), intent(in) :: t
      ierr = 2
      msg = path//': '//t
    end subroutine fail

    subroutine append_assignment(name)
      character(len=*), intent(in) :: name
      type(assignment), allocatable :: tmp(:)
      allocate(tmp(na + 1))
      if (na > 0) tmp(1:na) = asg(1:na)
      tmp(na + 1)%name = name
      allocate(tmp(na + 1)%items(0))
      call move_alloc(tmp, asg)
      na = na + 1
    end subroutine append_assignment

    subroutine append_item(ia, kind, txt)
      integer, intent(in) :: ia, kind
      character(len=*), intent(in) :: txt
      type(value_item), allocatable :: tmp(:)
      integer :: m
      m = size(asg(ia)%items)
      allocate(tmp(m + 1))
      if (m > 0) tmp(1:m) = asg(ia)%items(1:m)
      tmp(m + 1)%kind = kind
      tmp(m + 1)%text = txt
      call move_alloc(tmp, asg(ia)%items)
    end subroutine append_item

    !> A word: r*c repeats c (a null when c is empty) r times.
    subroutine add_word(ia, w)
      integer, intent(in) :: ia
      character(len=*), intent(in) :: w
      integer :: ks, r, j, ios
      ks = index(w, '*')
      if (ks > 1) then
        if (all_digits(w(1:ks-1))) then
          read(w(1:ks-1), *, iostat=ios) r
          if (ios == 0) then
            do j = 1, r
              if (ks == len(w)) then
                call append_item(ia, it_null, '')
              else
                call append_item(ia, it_word, w(ks+1:))
              end if
            end do
            return
          end if
        end if
      end if
      call append_item(ia, it_word, w)
    end subroutine add_word

  end subroutine parse_group

  !> Tokens from text(start:) to the terminator ('/', &END, $END); found = .false. at
  !> end of file (or inside a string) without one.
  subroutine lex(text, start, toks, nt, found)
    character(len=*), intent(in) :: text
    integer, intent(in) :: start
    type(token), allocatable, intent(out) :: toks(:)
    integer, intent(out) :: nt
    logical, intent(out) :: found
    integer :: i, j, n
    character(len=1) :: c, q
    character(len=:), allocatable :: s, w
    allocate(toks(16))
    s = ''
    w = ''
    nt = 0
    found = .false.
    n = len(text)
    i = start
    do while (i <= n)
      c = text(i:i)
      if (is_space(c)) then
        i = i + 1
      else if (c == '!') then
        j = index(text(i:), achar(10))
        if (j == 0) then
          i = n + 1
        else
          i = i + j
        end if
      else if (c == "'" .or. c == '"') then
        q = c
        s = ''
        j = i + 1
        do
          if (j > n) return
          if (text(j:j) == q) then
            if (j < n) then
              if (text(j+1:j+1) == q) then
                s = s//q
                j = j + 2
                cycle
              end if
            end if
            exit
          end if
          s = s//text(j:j)
          j = j + 1
        end do
        call push(k_str, s)
        i = j + 1
      else if (c == ',') then
        call push(k_comma, ',')
        i = i + 1
      else if (c == '=') then
        call push(k_eq, '=')
        i = i + 1
      else if (c == '/') then
        found = .true.
        return
      else
        j = i + 1
        do while (j <= n)
          if (is_word_end(text(j:j))) exit
          j = j + 1
        end do
        w = text(i:j-1)
        if (lower(w) == '&end' .or. lower(w) == '$end') then
          found = .true.
          return
        end if
        call push(k_word, w)
        i = j
      end if
    end do

  contains

    subroutine push(kind, txt)
      integer, intent(in) :: kind
      character(len=*), intent(in) :: txt
      type(token), allocatable :: tmp(:)
      if (nt == size(toks)) then
        allocate(tmp(2 * nt))
        tmp(1:nt) = toks(1:nt)
        call move_alloc(tmp, toks)
      end if
      nt = nt + 1
      toks(nt)%kind = kind
      toks(nt)%text = txt
    end subroutine push

  end subroutine lex

  ! ------------------------------------------------------------------------------------------
  ! Values: classification (inputs._word_value) and display (inputs._show)
  ! ------------------------------------------------------------------------------------------

  integer function classify(it) result(vk)
    type(value_item), intent(in) :: it
    if (it%kind == it_null) then
      vk = v_null
    else if (it%kind == it_str) then
      vk = v_str
    else if (is_int_word(it%text)) then
      vk = v_int
    else if (is_real_word(it%text) .or. is_nonfinite_word(it%text)) then
      vk = v_real
    else if (is_logical_word(it%text)) then
      vk = v_logical
    else
      vk = v_str
    end if
  end function classify

  !> A value as Python's _show prints what the Python reader made of it.
  function show(it) result(s)
    type(value_item), intent(in) :: it
    character(len=:), allocatable :: s
    character(len=:), allocatable :: w, l
    integer :: k
    select case (classify(it))
    case (v_null)
      s = 'None'
    case (v_int)
      ! str(int(word)): no '+', no leading zeros, no '-0'
      w = it%text
      k = 1
      if (w(1:1) == '+' .or. w(1:1) == '-') k = 2
      do while (k < len(w) .and. w(k:k) == '0')
        k = k + 1
      end do
      s = w(k:)
      if (w(1:1) == '-' .and. s /= '0') s = '-'//s
    case (v_real)
      s = repr_real(word_real(it%text))
    case (v_logical)
      l = lower(it%text)
      k = 1
      if (l(1:1) == '.') k = 2
      if (l(k:k) == 't') then
        s = '.TRUE.'
      else
        s = '.FALSE.'
      end if
    case default
      s = py_str(it%text)
    end select
  end function show

  function show_list(items) result(s)
    type(value_item), intent(in) :: items(:)
    character(len=:), allocatable :: s
    integer :: k
    s = show(items(1))
    do k = 2, size(items)
      s = s//', '//show(items(k))
    end do
  end function show_list

  !> Python's repr() of a str: single quotes unless the text holds ' and no ".
  function py_str(t) result(s)
    character(len=*), intent(in) :: t
    character(len=:), allocatable :: s
    character(len=1) :: q
    integer :: k
    q = "'"
    if (index(t, "'") > 0 .and. index(t, '"') == 0) q = '"'
    s = q
    do k = 1, len(t)
      if (t(k:k) == '\') then
        s = s//'\\'
      else if (t(k:k) == q) then
        s = s//'\'//q
      else
        s = s//t(k:k)
      end if
    end do
    s = s//q
  end function py_str

  !> The real of a word classified v_real or v_int (float() of Python: D exponents,
  !> NaN, Inf, Infinity; an overflow is +-inf, an underflow 0).
  real(dp) function word_real(w) result(r)
    character(len=*), intent(in) :: w
    character(len=:), allocatable :: l
    integer :: ios, ke
    l = lower(w)
    if (is_nonfinite_word(w)) then
      if (index(l, 'nan') > 0) then
        r = ieee_value(r, ieee_quiet_nan)
      else if (l(1:1) == '-') then
        r = ieee_value(r, ieee_negative_inf)
      else
        r = ieee_value(r, ieee_positive_inf)
      end if
      return
    end if
    do ke = 1, len(l)
      if (l(ke:ke) == 'd') l(ke:ke) = 'e'
    end do
    read(l, *, iostat=ios) r
    if (ios /= 0) then
      ke = index(l, 'e')
      if (ke > 0 .and. index(l(ke:), '-') == 0) then
        r = ieee_value(r, ieee_positive_inf)
        if (l(1:1) == '-') r = ieee_value(r, ieee_negative_inf)
      else
        r = 0
        if (l(1:1) == '-') r = -r
      end if
    end if
  end function word_real

  logical function fits_int32(w)
    character(len=*), intent(in) :: w
    integer(int64) :: v
    integer :: ios, k, nd
    ! more than 18 significant digits cannot fit, whatever their value
    k = 1
    if (w(1:1) == '+' .or. w(1:1) == '-') k = 2
    do while (k < len(w) .and. w(k:k) == '0')
      k = k + 1
    end do
    nd = len(w) - k + 1
    fits_int32 = .false.
    if (nd > 18) return
    read(w, *, iostat=ios) v
    if (ios /= 0) return
    fits_int32 = (v >= -2147483648_int64 .and. v <= 2147483647_int64)
  end function fits_int32

  ! --- the regular expressions of inputs.py, by hand ---

  !> [+-]?[0-9]+
  logical function is_int_word(w)
    character(len=*), intent(in) :: w
    integer :: k
    k = 1
    if (len(w) > 0) then
      if (w(1:1) == '+' .or. w(1:1) == '-') k = 2
    end if
    is_int_word = (k <= len(w))
    if (is_int_word) is_int_word = all_digits(w(k:))
  end function is_int_word

  !> [+-]?([0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)([eEdD][+-]?[0-9]+)?
  logical function is_real_word(w)
    character(len=*), intent(in) :: w
    integer :: k, n, nd1, nd2
    is_real_word = .false.
    n = len(w)
    k = 1
    if (n == 0) return
    if (w(1:1) == '+' .or. w(1:1) == '-') k = 2
    nd1 = count_digits(w, k)
    k = k + nd1
    nd2 = 0
    if (k <= n) then
      if (w(k:k) == '.') then
        k = k + 1
        nd2 = count_digits(w, k)
        k = k + nd2
      end if
    end if
    if (nd1 == 0 .and. nd2 == 0) return
    if (k <= n) then
      if (index('eEdD', w(k:k)) == 0) return
      k = k + 1
      if (k <= n) then
        if (w(k:k) == '+' .or. w(k:k) == '-') k = k + 1
      end if
      nd1 = count_digits(w, k)
      if (nd1 == 0) return
      k = k + nd1
    end if
    is_real_word = (k > n)
  end function is_real_word

  !> [+-]?(nan|inf|infinity), any case
  logical function is_nonfinite_word(w)
    character(len=*), intent(in) :: w
    character(len=:), allocatable :: l
    l = lower(w)
    if (len(l) > 0) then
      if (l(1:1) == '+' .or. l(1:1) == '-') l = l(2:)
    end if
    is_nonfinite_word = (l == 'nan' .or. l == 'inf' .or. l == 'infinity')
  end function is_nonfinite_word

  !> \.?[tf]\.? | \.(true|false)\. | true | false, any case
  logical function is_logical_word(w)
    character(len=*), intent(in) :: w
    character(len=:), allocatable :: l
    l = lower(w)
    is_logical_word = any([character(len=7) :: 't', '.t', 't.', '.t.', 'f', '.f', 'f.', '.f.', &
         '.true.', '.false.', 'true', 'false'] == l) .and. len(l) <= 7
  end function is_logical_word

  integer function count_digits(w, k) result(nd)
    character(len=*), intent(in) :: w
    integer, intent(in) :: k
    nd = 0
    do while (k + nd <= len(w))
      if (w(k+nd:k+nd) < '0' .or. w(k+nd:k+nd) > '9') exit
      nd = nd + 1
    end do
  end function count_digits

  logical function all_digits(w)
    character(len=*), intent(in) :: w
    all_digits = (len(w) > 0 .and. count_digits(w, 1) == len(w))
  end function all_digits

  logical function is_identifier(w)
    character(len=*), intent(in) :: w
    integer :: k
    is_identifier = .false.
    if (len(w) == 0) return
    if (.not. is_letter(w(1:1))) return
    do k = 2, len(w)
      if (.not. is_ident_char(w(k:k))) return
    end do
    is_identifier = .true.
  end function is_identifier

  logical function is_letter(c)
    character(len=1), intent(in) :: c
    is_letter = (c >= 'a' .and. c <= 'z') .or. (c >= 'A' .and. c <= 'Z')
  end function is_letter

  logical function is_ident_char(c)
    character(len=1), intent(in) :: c
    is_ident_char = is_letter(c) .or. (c >= '0' .and. c <= '9') .or. c == '_'
  end function is_ident_char

  logical function is_space(c)
    character(len=1), intent(in) :: c
    is_space = (c == ' ' .or. c == achar(9) .or. c == achar(10) .or. c == achar(11) .or. &
         c == achar(12) .or. c == achar(13))
  end function is_space

  logical function is_word_end(c)
    character(len=1), intent(in) :: c
    is_word_end = is_space(c) .or. index(",=/!'"//'"', c) > 0
  end function is_word_end

  ! --- small helpers ---

  integer function findloc_name(name)
    character(len=*), intent(in) :: name
    integer :: k
    findloc_name = 0
    do k = 1, input_nvar
      if (trim(input_name(k)) == name) then
        findloc_name = k
        return
      end if
    end do
  end function findloc_name

  integer function find_assignment(asg, name) result(k)
    type(assignment), intent(in) :: asg(:)
    character(len=*), intent(in) :: name
    do k = 1, size(asg)
      if (asg(k)%name == name) return
    end do
    k = 0
  end function find_assignment

  !> Python keeps None for an empty value or a single null.
  logical function non_null(as)
    type(assignment), intent(in) :: as
    non_null = .false.
    if (size(as%items) == 0) return
    if (size(as%items) == 1 .and. as%items(1)%kind == it_null) return
    non_null = .true.
  end function non_null

  logical function has_value(asg, name)
    type(assignment), intent(in) :: asg(:)
    character(len=*), intent(in) :: name
    integer :: k
    k = find_assignment(asg, name)
    has_value = .false.
    if (k > 0) has_value = non_null(asg(k))
  end function has_value

  !> The whitespace-separated words of `line`.
  subroutine split_ws(line, toks)
    character(len=*), intent(in) :: line
    character(len=64), allocatable, intent(inout) :: toks(:)
    integer :: i, j, n, m
    character(len=64) :: buf(256)
    n = len(line)
    m = 0
    i = 1
    do while (i <= n)
      if (is_space(line(i:i))) then
        i = i + 1
        cycle
      end if
      j = i
      do while (j <= n)
        if (is_space(line(j:j))) exit
        j = j + 1
      end do
      m = m + 1
      if (m <= size(buf)) buf(m) = line(i:j-1)
      i = j
    end do
    if (allocated(toks)) deallocate(toks)
    allocate(toks(min(m, size(buf))))
    toks = buf(1:min(m, size(buf)))
  end subroutine split_ws

end module input_reader
