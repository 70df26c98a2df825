!> checksum: SHA-256 checksum files beside the dumps (restart.sph.sha256, outNNN.sph.sha256,
!> crash_NNNNNN.sph.sha256, restart.aux.sha256), written with every dump and verified on a
!> restart (README, "Reliability").
!>
!> Format: the text of `sha256sum`, one line '<64 lower-case hex digits>  <file name>' per
!> version of the file (so `sha256sum -c restart.sph.sha256` checks a dump by hand). A reader
!> accepts the file when its SHA-256 equals the digest of any line; the name on the line is
!> not compared (a dump copied together with its .sha256 under a new name stays verified).
!>
!> Writing (with dump_io's temporary file + rename): at every moment the checksum file lists
!> the digest of the version of the file that is in place, so a kill -9 anywhere leaves a
!> verifiable pair:
!>   1. checksum_prepare, before the rename: when no file is in place yet, the checksum file
!>      gets the new digest; when one is in place with a checksum file, that file gets the new
!>      digest on top of its old lines (both versions listed); when a file is in place without
!>      one (a legacy dump), nothing is written yet;
!>   2. the caller renames the temporary over the file;
!>   3. checksum_complete: the checksum file gets the new digest alone (unless step 1 already
!>      wrote exactly that).
!> Each checksum file is itself written atomically (temporary '.<name>.sha256.tmp', fsync,
!> rename, fsync of the folder).
!>
!> Verifying (checksum_verify): no checksum file -> a legacy dump (the original's, or one a
!> user renamed), accepted, the caller notes it in the log; a digest that matches no line ->
!> refused with one line naming the file; a checksum file without any valid line -> refused
!> naming the checksum file. The messages are those of starcrash.io (read_dump).
!>
!> SHA-256 itself is fortran/sha256.c (plain C, called through ISO_C_BINDING).
module checksum
  use, intrinsic :: iso_fortran_env, only: int8, int64, output_unit
  use, intrinsic :: iso_c_binding, only: c_int, c_char, c_null_char, c_int64_t, c_loc, c_ptr
  use posix, only: c_open, c_close, c_fsync, c_rename
  implicit none
  private

  public :: sha256_state, sha256_init, sha256_update, sha256_hex, sha256_of
  public :: sidecar_name, checksum_prepare, checksum_complete, checksum_verify
  public :: fsync_path, rename_path, delete_file
  public :: verified, no_checksum, mismatch

  !> checksum_verify outcomes
  integer, parameter :: verified = 0, no_checksum = 1, mismatch = 2
  !> old digests carried over by checksum_prepare (versions left by repeated crashes)
  integer, parameter :: max_lines = 8

  !> The opaque state of fortran/sha256.c (at most 128 bytes, 8-byte aligned).
  type :: sha256_state
    integer(int64) :: st(16) = 0
  end type sha256_state

  interface
    integer(c_int) function c_sha256_state_bytes() bind(c, name='sc_sha256_state_bytes')
      import :: c_int
    end function c_sha256_state_bytes
    subroutine c_sha256_init(state) bind(c, name='sc_sha256_init')
      import :: int64
      integer(int64), intent(inout) :: state(*)
    end subroutine c_sha256_init
    subroutine c_sha256_update(state, data, n) bind(c, name='sc_sha256_update')
      import :: int64, c_ptr, c_int64_t
      integer(int64), intent(inout) :: state(*)
      type(c_ptr), value :: data
      integer(c_int64_t), value :: n
    end subroutine c_sha256_update
    subroutine c_sha256_final(state, hex) bind(c, name='sc_sha256_final')
      import :: int64, c_char
      integer(int64), intent(inout) :: state(*)
      character(kind=c_char), intent(out) :: hex(64)
    end subroutine c_sha256_final
  end interface

contains

  ! ------------------------------------------------------------------------------------------
  ! SHA-256
  ! ------------------------------------------------------------------------------------------

  subroutine sha256_init(s)
    type(sha256_state), intent(out) :: s
    if (c_sha256_state_bytes() > 8 * size(s%st)) error stop 'checksum: SHA-256 state too large'
    call c_sha256_init(s%st)
  end subroutine sha256_init

  !> Add the bytes of `data` to the digest.
  subroutine sha256_update(s, data)
    type(sha256_state), intent(inout) :: s
    integer(int8), intent(in), target, contiguous :: data(:)
    if (size(data) == 0) return
    call c_sha256_update(s%st, c_loc(data), int(size(data, kind=int64), c_int64_t))
  end subroutine sha256_update

  !> The digest as 64 lower-case hexadecimal characters (ends the state: init again to reuse).
  function sha256_hex(s) result(hex)
    type(sha256_state), intent(inout) :: s
    character(len=64) :: hex
    character(kind=c_char) :: h(64)
    integer :: k
    call c_sha256_final(s%st, h)
    do k = 1, 64
      hex(k:k) = h(k)
    end do
  end function sha256_hex

  !> SHA-256 of one buffer.
  function sha256_of(data) result(hex)
    integer(int8), intent(in), contiguous :: data(:)
    character(len=64) :: hex
    type(sha256_state) :: s
    call sha256_init(s)
    call sha256_update(s, data)
    hex = sha256_hex(s)
  end function sha256_of

  ! ------------------------------------------------------------------------------------------
  ! Checksum files
  ! ------------------------------------------------------------------------------------------

  !> The checksum file of `path`: path.sha256 (the same folder).
  function sidecar_name(path) result(name)
    character(len=*), intent(in) :: path
    character(len=:), allocatable :: name
    name = path//'.sha256'
  end function sidecar_name

  !> Step 1 (before the caller renames the temporary over `path`): see the module header.
  !> ios /= 0 and msg when the checksum file cannot be written (the caller then keeps the
  !> old file); `wrote_final` tells checksum_complete that nothing is left to do.
  subroutine checksum_prepare(path, digest, wrote_final, ios, msg)
    character(len=*), intent(in) :: path
    character(len=64), intent(in) :: digest
    logical, intent(out) :: wrote_final
    integer, intent(out) :: ios
    character(len=*), intent(out) :: msg
    character(len=64) :: old(max_lines)
    integer :: nold, k
    logical :: have_file, have_sidecar
    character(len=64), allocatable :: lines(:)
    ios = 0
    msg = ''
    wrote_final = .false.
    inquire(file=path, exist=have_file)
    inquire(file=sidecar_name(path), exist=have_sidecar)
    if (have_file .and. .not. have_sidecar) return   ! a legacy file in place: step 3 only
    nold = 0
    if (have_file) call read_digests(sidecar_name(path), old, nold)
    allocate(lines(1 + nold))
    lines(1) = digest
    do k = 1, nold
      lines(1 + k) = old(k)
    end do
    call write_sidecar(path, lines, ios, msg)
    wrote_final = (ios == 0 .and. nold == 0)
  end subroutine checksum_prepare

  !> Step 3 (after the rename): the checksum file lists `digest` alone. A failure is only
  !> reported (the file prepared in step 1, if any, still lists the digest of `path`).
  subroutine checksum_complete(path, digest, wrote_final)
    character(len=*), intent(in) :: path
    character(len=64), intent(in) :: digest
    logical, intent(in) :: wrote_final
    integer :: ios
    character(len=512) :: msg
    if (wrote_final) return
    call write_sidecar(path, [digest], ios, msg)
    if (ios /= 0) write(output_unit, '(a)') ' DUMP: warning: '//trim(msg)
  end subroutine checksum_complete

  !> Compare `digest` (of the bytes of `path` just read) with path.sha256.
  !> status: verified, no_checksum (no checksum file: a legacy file) or mismatch (msg is
  !> the one-line refusal naming the file).
  subroutine checksum_verify(path, digest, status, msg)
    character(len=*), intent(in) :: path
    character(len=64), intent(in) :: digest
    integer, intent(out) :: status
    character(len=*), intent(out) :: msg
    character(len=64) :: old(max_lines)
    integer :: nold
    logical :: exists
    msg = ''
    inquire(file=sidecar_name(path), exist=exists)
    if (.not. exists) then
      status = no_checksum
      return
    end if
    call read_digests(sidecar_name(path), old, nold)
    if (nold == 0) then
      status = mismatch
      msg = sidecar_name(path)//': not a checksum file (expected lines '// &
           "'<64 hex digits>  NAME', as sha256sum writes)"
    else if (any(old(1:nold) == digest)) then
      status = verified
    else
      status = mismatch
      msg = path//': does not match its checksum in '//sidecar_name(path)// &
           ' (changed after it was written: damaged storage, or replaced by another '// &
           'file; delete '//sidecar_name(path)//' to use it anyway)'
    end if
  end subroutine checksum_verify

  !> The digests of a checksum file, at most max_lines (lines that are not
  !> '<64 hex>  name' or '<64 hex> *name' are skipped).
  subroutine read_digests(side, digests, n)
    character(len=*), intent(in) :: side
    character(len=64), intent(out) :: digests(max_lines)
    integer, intent(out) :: n
    character(len=1024) :: line
    integer :: unit, ios
    n = 0
    digests = ''
    open(newunit=unit, file=side, status='old', action='read', form='formatted', iostat=ios)
    if (ios /= 0) return
    do
      read(unit, '(a)', iostat=ios) line
      if (ios /= 0) exit
      if (.not. is_hex64(line(1:64))) cycle
      if (line(65:65) /= ' ' .or. (line(66:66) /= ' ' .and. line(66:66) /= '*')) cycle
      if (len_trim(line) < 67) cycle
      n = n + 1
      digests(n) = line(1:64)
      if (n == max_lines) exit
    end do
    close(unit)
  end subroutine read_digests

  pure logical function is_hex64(s)
    character(len=64), intent(in) :: s
    is_hex64 = verify(s, '0123456789abcdef') == 0
  end function is_hex64

  !> path.sha256 with one line per digest, atomically (temporary, fsync, rename, fsync of
  !> the folder).
  subroutine write_sidecar(path, digests, ios, msg)
    character(len=*), intent(in) :: path
    character(len=64), intent(in) :: digests(:)
    integer, intent(out) :: ios
    character(len=*), intent(out) :: msg
    character(len=:), allocatable :: side, tmp, base, folder
    character(len=256) :: iom
    integer :: unit, k, islash, ios2
    logical :: synced
    msg = ''
    side = sidecar_name(path)
    islash = index(side, '/', back=.true.)
    tmp = side(1:islash)//'.'//side(islash+1:)//'.tmp'
    base = path(index(path, '/', back=.true.)+1:)
    open(newunit=unit, file=tmp, status='replace', action='write', form='formatted', &
         iostat=ios, iomsg=iom)
    if (ios /= 0) then
      msg = side//': cannot create temporary file '//tmp//': '//trim(iom)
      return
    end if
    do k = 1, size(digests)
      write(unit, '(a)', iostat=ios, iomsg=iom) digests(k)//'  '//base
      if (ios /= 0) exit
    end do
    close(unit, iostat=ios2)
    if (ios == 0) ios = ios2
    if (ios /= 0) then
      msg = side//': write failed: '//trim(iom)
      call delete_file(tmp)
      return
    end if
    if (.not. fsync_path(tmp)) then
      ios = 2
      msg = side//': fsync of the temporary file '//tmp//' failed'
      call delete_file(tmp)
      return
    end if
    if (.not. rename_path(tmp, side)) then
      ios = 2
      msg = side//': cannot rename '//tmp//' over it'
      call delete_file(tmp)
      return
    end if
    if (islash > 0) then
      folder = side(1:islash)
    else
      folder = '.'
    end if
    synced = fsync_path(folder)
  end subroutine write_sidecar

  ! ------------------------------------------------------------------------------------------
  ! File helpers (shared with dump_io)
  ! ------------------------------------------------------------------------------------------

  !> fsync(2) the file or folder `path` through a read-only descriptor (Linux and the
  !> BSDs flush a file's data through any descriptor). ok = .false. when it cannot be
  !> opened or the fsync fails.
  logical function fsync_path(path) result(ok)
    character(len=*), intent(in) :: path
    integer(c_int), parameter :: o_rdonly = 0
    integer(c_int) :: fd, r
    fd = c_open(path//c_null_char, o_rdonly)
    ok = (fd >= 0)
    if (.not. ok) return
    r = c_fsync(fd)
    ok = (r == 0)
    r = c_close(fd)
  end function fsync_path

  !> rename(2): atomic within a folder.
  logical function rename_path(oldpath, newpath) result(ok)
    character(len=*), intent(in) :: oldpath, newpath
    ok = c_rename(oldpath//c_null_char, newpath//c_null_char) == 0
  end function rename_path

  subroutine delete_file(name)
    character(len=*), intent(in) :: name
    integer :: unit, ios
    open(newunit=unit, file=name, status='old', iostat=ios)
    if (ios == 0) close(unit, status='delete', iostat=ios)
  end subroutine delete_file

end module checksum
