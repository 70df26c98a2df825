!> mesa_profile: the reader of MESA stellar-structure profiles (profileN.data) for the setup
!> of INAME 'erg' (module setups_profile).
!>
!> A profile is text: line 1 header column numbers, line 2 header names, line 3 header values,
!> line 4 blank, line 5 column numbers, line 6 column names, then one row per zone from the
!> surface (line 7) to the centre. Columns are found by name with the alternatives of
!> python/starcrash/mesa.py (read_mesa_profile), whose checks, order and one-line messages
!> this reader shares, so that `starcrash run` and starcrash.x refuse a bad profile alike:
!>   mass [Msun] (or q, xq with the header's star_mass); radius [Rsun], logR, radius_cm,
!>   logR_cm; rho, density, logRho; pressure, logP; temperature, logT (checked when present);
!>   X: x_mass_fraction_H, h1, x; Y: y_mass_fraction_He, he4 (+ he3), y; Z:
!>   z_mass_fraction_metals, z, else 1 - X - Y. Msun and Rsun are the header's msun, rsun, or
!>   MESA r12778's 1.9892e33 g and 6.9598e10 cm.
!> The profile comes back in cgs, from the centre out.
module mesa_profile
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  use kinds, only: dp
  use parallel, only: repr_real
  use text_case, only: istr
  implicit none
  private

  real(dp), parameter :: msun_r12778 = 1.9892e33_dp, rsun_r12778 = 6.9598e10_dp
  real(dp), parameter :: abundance_roundoff = 1.0e-10_dp   !< MESA's solver round-off of X, Y, Z
  integer, parameter :: first_row = 7
  integer, parameter :: maxline = 65536

  !> A profile in cgs, centre first (index 1 = the innermost zone).
  type, public :: stellar_profile
    integer :: nz = 0
    real(dp), allocatable :: mass(:), radius(:), rho(:), pressure(:)
    real(dp), allocatable :: xh(:), yhe(:), zmet(:)   !< allocated when the file has X and Y
    real(dp) :: star_mass = 0, star_radius = 0
  end type stellar_profile

  public :: read_mesa_profile

  !> one whitespace-separated field of a line
  type :: field_text
    character(len=:), allocatable :: s
  end type field_text

contains

  !> Read `path` into prof; ierr /= 0 and a one-line errmsg naming the file (and the line and
  !> column where it applies) otherwise.
  subroutine read_mesa_profile(path, prof, ierr, errmsg)
    character(len=*), intent(in) :: path
    type(stellar_profile), intent(out) :: prof
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: errmsg
    character(len=maxline) :: line
    type(field_text), allocatable :: hnames(:), hvals(:), cnames(:), cnums(:), f(:)
    type(field_text), allocatable :: rows(:,:)
    integer :: unit, ios, nline, ncol, nrows, cap, k, nz_hdr
    logical :: exists
    real(dp) :: msun, rsun, star_mass_hdr
    real(dp), allocatable :: mass(:), radius(:), rho(:), pres(:), temp(:), xh(:), yhe(:), &
         zm(:), raw_m(:), raw_r(:), he3(:)
    character(len=:), allocatable :: mname, rname, row_error
    logical :: got

    ierr = 0
    errmsg = ''
    inquire(file=path, exist=exists)
    if (.not. exists) then
      call fail(trim(path)//': no such file')
      return
    end if
    open(newunit=unit, file=path, status='old', action='read', iostat=ios)
    if (ios /= 0) then
      call fail(trim(path)//': cannot read')
      return
    end if
    row_error = ''
    nline = 0
    nrows = 0
    cap = 0
    ncol = 0
    do
      read(unit, '(a)', iostat=ios) line
      if (ios /= 0) exit
      nline = nline + 1
      select case (nline)
      case (2)
        call split(line, hnames)
      case (3)
        call split(line, hvals)
      case (5)
        call split(line, cnums)
      case (6)
        call split(line, cnames)
        ncol = size(cnames)
        cap = 1024
        allocate(rows(ncol, cap))
      case (7:)
        if (len_trim(line) == 0) then
          ! trailing blank lines are ignored, inner ones are rows with too few fields
          nrows = nrows + 1
          if (nrows > cap) call grow()
          rows(:, nrows) = field_text('')
          cycle
        end if
        call split(line, f)
        if (size(f) /= ncol) then
          ! reported after the checks of the header lines, as starcrash.mesa does
          if (len(row_error) == 0) then
            if (size(f) < ncol) then
              row_error = trim(path)//': line '//istr(nline)//': too few fields ('// &
                   istr(size(f))//' for the '//istr(ncol)//' columns of line 6): truncated file'
            else
              row_error = trim(path)//': line '//istr(nline)//': too many fields ('// &
                   istr(size(f))//' for the '//istr(ncol)//' columns of line 6)'
            end if
          end if
          nrows = nrows + 1
          if (nrows > cap) call grow()
          rows(:, nrows) = field_text('?')
          cycle
        end if
        nrows = nrows + 1
        if (nrows > cap) call grow()
        do k = 1, ncol
          rows(k, nrows)%s = f(k)%s
        end do
      end select
    end do
    close(unit)
    ! trailing blank lines are not rows
    do while (nrows > 0)
      if (.not. allocated(rows(1, nrows)%s)) exit
      if (len(rows(1, nrows)%s) > 0) exit
      nrows = nrows - 1
    end do
    if (nline < first_row) then
      call fail(trim(path)//': truncated file: '//istr(nline)//' lines, a MESA profile has '// &
           '6 header lines and at least one zone row')
      return
    end if
    if (size(hnames) /= size(hvals)) then
      call fail(trim(path)//': line 3: '//istr(size(hvals))//' header values for the '// &
           istr(size(hnames))//' header names of line 2')
      return
    end if
    if (ncol == 0) then
      call fail(trim(path)//': line 6: no column names')
      return
    end if
    if (size(cnums) /= ncol) then
      call fail(trim(path)//': line 5: '//istr(size(cnums))//' column numbers for the '// &
           istr(ncol)//' column names of line 6')
      return
    end if
    ! rows in file order: an inner blank line is a row of no fields
    do k = 1, nrows
      if (len(rows(1, k)%s) == 0 .and. len(row_error) == 0) then
        row_error = trim(path)//': line '//istr(first_row + k - 1)//': too few fields (0 for '// &
             'the '//istr(ncol)//' columns of line 6): truncated file'
      end if
      if (len(row_error) > 0) exit
    end do
    if (len(row_error) > 0) then
      call fail(row_error)
      return
    end if
    if (nrows == 0) then
      call fail(trim(path)//': truncated file: no zone rows after the column names of line 6')
      return
    end if
    nz_hdr = int(header_real('num_zones', -1.0_dp))
    if (nz_hdr >= 0 .and. nz_hdr /= nrows) then
      call fail(trim(path)//': line '//istr(first_row + nrows - 1)//': '//istr(nrows)// &
           " zone rows but the header's num_zones = "//istr(nz_hdr)// &
           trim(merge(': truncated file', '                ', nrows < nz_hdr)))
      return
    end if
    msun = header_real('msun', -1.0_dp)
    if (.not. msun > 0) msun = msun_r12778
    rsun = header_real('rsun', -1.0_dp)
    if (.not. rsun > 0) rsun = rsun_r12778
    star_mass_hdr = header_real('star_mass', -1.0_dp)

    ! enclosed mass
    if (has('mass')) then
      mname = 'mass'
      call column(mname, raw_m); if (ierr /= 0) return
      call check_finite(raw_m, mname); if (ierr /= 0) return
      mass = raw_m * msun
    else
      mname = first_of(['q ', 'xq'])
      if (len(mname) == 0) then
        call fail(trim(path)//': line 6: no mass column (looked for mass, q, xq)')
        return
      end if
      if (.not. star_mass_hdr > 0) then
        call fail(trim(path)//": line 3: column '"//mname//"' needs the header's star_mass, "// &
             'which is missing or not positive')
        return
      end if
      call column(mname, raw_m); if (ierr /= 0) return
      call check_finite(raw_m, mname); if (ierr /= 0) return
      if (mname == 'q') then
        mass = raw_m * star_mass_hdr * msun
      else
        mass = (1.0_dp - raw_m) * star_mass_hdr * msun
      end if
    end if
    call check_positive(mass, mname, raw_m); if (ierr /= 0) return
    call check_decreasing(mass, mname, raw_m); if (ierr /= 0) return

    ! radius
    rname = first_of(['radius   ', 'logR     ', 'radius_cm', 'logR_cm  '])
    if (len(rname) == 0) then
      call fail(trim(path)//': line 6: no radius column (looked for radius, logR, radius_cm, '// &
           'logR_cm)')
      return
    end if
    call column(rname, raw_r); if (ierr /= 0) return
    call check_finite(raw_r, rname); if (ierr /= 0) return
    if (rname(1:3) == 'log') then
      radius = 10.0_dp**raw_r
    else
      radius = raw_r
    end if
    if (rname == 'radius' .or. rname == 'logR') radius = radius * rsun
    call check_finite(radius, rname); if (ierr /= 0) return
    call check_positive(radius, rname, raw_r); if (ierr /= 0) return
    call check_decreasing(radius, rname, raw_r); if (ierr /= 0) return

    call linear_or_log(['rho    ', 'density'], ['logRho'], 'density', .true., rho, got)
    if (ierr /= 0) return
    call linear_or_log(['pressure'], ['logP'], 'pressure', .true., pres, got)
    if (ierr /= 0) return
    call linear_or_log(['temperature'], ['logT'], 'temperature', .false., temp, got)
    if (ierr /= 0) return

    ! composition
    call abundance(first_of(['x_mass_fraction_H', 'h1               ', 'x                ']), xh)
    if (ierr /= 0) return
    call abundance(first_of(['y_mass_fraction_He', 'he4               ', 'y                 ']), &
         yhe)
    if (ierr /= 0) return
    if (allocated(yhe) .and. first_of(['y_mass_fraction_He', 'he4               ', &
         'y                 ']) == 'he4' .and. has('he3')) then
      call abundance('he3', he3); if (ierr /= 0) return
      yhe = yhe + he3
    end if
    call abundance(first_of(['z_mass_fraction_metals', 'z                     ']), zm)
    if (ierr /= 0) return
    if (.not. allocated(zm) .and. allocated(xh) .and. allocated(yhe)) &
         zm = max(1.0_dp - xh - yhe, 0.0_dp)

    prof%nz = nrows
    prof%mass = mass(nrows:1:-1)
    prof%radius = radius(nrows:1:-1)
    prof%rho = rho(nrows:1:-1)
    prof%pressure = pres(nrows:1:-1)
    if (allocated(xh) .and. allocated(yhe)) then
      prof%xh = xh(nrows:1:-1)
      prof%yhe = yhe(nrows:1:-1)
      prof%zmet = zm(nrows:1:-1)
    end if
    prof%star_mass = mass(1)
    if (star_mass_hdr > 0) prof%star_mass = star_mass_hdr * msun
    prof%star_radius = radius(1)

  contains

    subroutine fail(text)
      character(len=*), intent(in) :: text
      ierr = 2
      errmsg = text
    end subroutine fail

    subroutine grow()
      type(field_text), allocatable :: tmp(:,:)
      integer :: i, j
      allocate(tmp(ncol, 2 * cap))
      do j = 1, cap
        do i = 1, ncol
          if (allocated(rows(i, j)%s)) tmp(i, j)%s = rows(i, j)%s
        end do
      end do
      call move_alloc(tmp, rows)
      cap = 2 * cap
    end subroutine grow

    logical function has(name)
      character(len=*), intent(in) :: name
      integer :: j
      has = .false.
      do j = 1, ncol
        if (cnames(j)%s == name) then
          has = .true.
          return
        end if
      end do
    end function has

    !> The first of the candidate names among the columns ('' when none).
    function first_of(cands) result(name)
      character(len=*), intent(in) :: cands(:)
      character(len=:), allocatable :: name
      integer :: j
      name = ''
      do j = 1, size(cands)
        if (has(trim(cands(j)))) then
          name = trim(cands(j))
          return
        end if
      end do
    end function first_of

    !> A header value by name as a real (dflt when missing or not a number).
    real(dp) function header_real(name, dflt)
      character(len=*), intent(in) :: name
      real(dp), intent(in) :: dflt
      integer :: j, ios2
      real(dp) :: v
      header_real = dflt
      do j = 1, size(hnames)
        if (hnames(j)%s == name) then
          read(hvals(j)%s, *, iostat=ios2) v
          if (ios2 == 0) header_real = v
          return
        end if
      end do
    end function header_real

    !> The values of column `name`, file order; a non-numeric value names line and column.
    subroutine column(name, vals)
      character(len=*), intent(in) :: name
      real(dp), allocatable, intent(out) :: vals(:)
      integer :: j, i, ios2
      do j = 1, ncol
        if (cnames(j)%s == name) exit
      end do
      allocate(vals(nrows))
      do i = 1, nrows
        read(rows(j, i)%s, *, iostat=ios2) vals(i)
        if (ios2 /= 0 .or. .not. numeric(rows(j, i)%s)) then
          call fail(trim(path)//': line '//istr(first_row + i - 1)//", column '"//name// &
               "': non-numeric value '"//rows(j, i)%s//"'")
          return
        end if
      end do
    end subroutine column

    subroutine check_finite(vals, name)
      real(dp), intent(in) :: vals(:)
      character(len=*), intent(in) :: name
      integer :: i
      do i = 1, size(vals)
        if (.not. ieee_is_finite(vals(i))) then
          call fail(trim(path)//': line '//istr(first_row + i - 1)//", column '"//name// &
               "': non-finite value "//py_nonfinite(vals(i)))
          return
        end if
      end do
    end subroutine check_finite

    subroutine check_positive(vals, name, raw)
      real(dp), intent(in) :: vals(:), raw(:)
      character(len=*), intent(in) :: name
      integer :: i
      do i = 1, size(vals)
        if (.not. vals(i) > 0) then
          call fail(trim(path)//': line '//istr(first_row + i - 1)//", column '"//name// &
               "': value "//repr_real(raw(i))//' is not positive')
          return
        end if
      end do
    end subroutine check_positive

    !> File order runs from the surface inward: mass and radius must fall strictly.
    subroutine check_decreasing(vals, name, raw)
      real(dp), intent(in) :: vals(:), raw(:)
      character(len=*), intent(in) :: name
      integer :: i
      do i = 2, size(vals)
        if (.not. vals(i) < vals(i - 1)) then
          call fail(trim(path)//': line '//istr(first_row + i - 1)//", column '"//name// &
               "': not monotonic ("//repr_real(raw(i))//' after '//repr_real(raw(i - 1))// &
               '; rows must run from the surface inward with decreasing '//name//')')
          return
        end if
      end do
    end subroutine check_decreasing

    !> A positive quantity from its first linear or log10 column.
    subroutine linear_or_log(linear, logs, what, required, vals, found)
      character(len=*), intent(in) :: linear(:), logs(:), what
      logical, intent(in) :: required
      real(dp), allocatable, intent(out) :: vals(:)
      logical, intent(out) :: found
      character(len=:), allocatable :: name, looked
      real(dp), allocatable :: raw(:)
      logical :: is_log
      integer :: j
      found = .false.
      is_log = .false.
      name = first_of(linear)
      if (len(name) == 0) then
        name = first_of(logs)
        is_log = .true.
      end if
      if (len(name) == 0) then
        if (required) then
          looked = trim(linear(1))
          do j = 2, size(linear)
            looked = looked//', '//trim(linear(j))
          end do
          do j = 1, size(logs)
            looked = looked//', '//trim(logs(j))
          end do
          call fail(trim(path)//': line 6: no '//what//' column (looked for '//looked//')')
        end if
        return
      end if
      call column(name, raw); if (ierr /= 0) return
      call check_finite(raw, name); if (ierr /= 0) return
      if (is_log) then
        vals = 10.0_dp**raw
      else
        vals = raw
      end if
      call check_finite(vals, name); if (ierr /= 0) return
      call check_positive(vals, name, raw); if (ierr /= 0) return
      found = .true.
    end subroutine linear_or_log

    subroutine abundance(name, vals)
      character(len=*), intent(in) :: name
      real(dp), allocatable, intent(out) :: vals(:)
      integer :: i
      if (len(name) == 0) return
      call column(name, vals); if (ierr /= 0) return
      call check_finite(vals, name); if (ierr /= 0) return
      do i = 1, nrows
        if (vals(i) < -abundance_roundoff) then
          call fail(trim(path)//': line '//istr(first_row + i - 1)//", column '"//name// &
               "': negative mass fraction "//repr_real(vals(i)))
          return
        end if
      end do
      vals = max(vals, 0.0_dp)
    end subroutine abundance

  end subroutine read_mesa_profile

  !> The fields of a line split at blanks (a double-quoted field may hold blanks).
  subroutine split(line, f)
    character(len=*), intent(in) :: line
    type(field_text), allocatable, intent(out) :: f(:)
    type(field_text) :: buf(4096)
    integer :: i, n, j, last
    n = 0
    i = 1
    last = len_trim(line)
    do while (i <= last)
      if (line(i:i) == ' ' .or. line(i:i) == char(9)) then
        i = i + 1
        cycle
      end if
      j = i
      if (line(i:i) == '"') then
        j = index(line(i+1:last), '"')
        if (j == 0) then
          j = last
        else
          j = i + j
        end if
      else
        do while (j < last)
          if (line(j+1:j+1) == ' ' .or. line(j+1:j+1) == char(9)) exit
          j = j + 1
        end do
      end if
      n = n + 1
      if (n <= size(buf)) buf(n)%s = line(i:j)
      i = j + 1
    end do
    n = min(n, size(buf))
    allocate(f(n))
    do i = 1, n
      f(i)%s = buf(i)%s
    end do
  end subroutine split

  !> The token reads as a number the way Python's float() does (digits, sign, point, exponent
  !> with e/E, or nan/inf): Fortran's list-directed read also takes 1.0d0, 'T', commas...
  pure logical function numeric(tok)
    character(len=*), intent(in) :: tok
    integer :: i
    character(len=len(tok)) :: low
    low = tok
    do i = 1, len(tok)
      if (low(i:i) >= 'A' .and. low(i:i) <= 'Z') low(i:i) = achar(iachar(low(i:i)) + 32)
    end do
    select case (trim(adjustl(low)))
    case ('nan', '+nan', '-nan', 'inf', '+inf', '-inf', 'infinity', '+infinity', '-infinity')
      numeric = .true.
      return
    end select
    numeric = verify(trim(tok), '0123456789+-.eE') == 0 .and. scan(tok, '0123456789') > 0
  end function numeric

  !> Python's repr of a non-finite float: nan, inf, -inf.
  pure function py_nonfinite(v) result(s)
    real(dp), intent(in) :: v
    character(len=:), allocatable :: s
    if (v /= v) then
      s = 'nan'
    else if (v > 0) then
      s = 'inf'
    else
      s = '-inf'
    end if
  end function py_nonfinite

end module mesa_profile
