!> posix: the few POSIX calls of libc that Fortran has no statement for, as ISO_C_BINDING
!> interfaces, written once for module checksum (fsync, rename of dumps) and for the
!> program's signal handler (module signals: stdout to /dev/null).
!> open(2) is variadic; its mode argument is read only with O_CREAT, which no caller
!> passes, so the two-argument interface is safe.
module posix
  use, intrinsic :: iso_c_binding, only: c_int, c_char
  implicit none
  private
  public :: c_open, c_close, c_fsync, c_rename, c_dup2

  interface
    function c_open(path, flags) bind(c, name='open') result(fd)
      import :: c_int, c_char
      character(kind=c_char), intent(in) :: path(*)
      integer(c_int), value :: flags
      integer(c_int) :: fd
    end function c_open
    function c_close(fd) bind(c, name='close') result(r)
      import :: c_int
      integer(c_int), value :: fd
      integer(c_int) :: r
    end function c_close
    function c_fsync(fd) bind(c, name='fsync') result(r)
      import :: c_int
      integer(c_int), value :: fd
      integer(c_int) :: r
    end function c_fsync
    function c_rename(oldpath, newpath) bind(c, name='rename') result(r)
      import :: c_int, c_char
      character(kind=c_char), intent(in) :: oldpath(*), newpath(*)
      integer(c_int) :: r
    end function c_rename
    function c_dup2(oldfd, newfd) bind(c, name='dup2') result(r)
      import :: c_int
      integer(c_int), value :: oldfd, newfd
      integer(c_int) :: r
    end function c_dup2
  end interface
end module posix
