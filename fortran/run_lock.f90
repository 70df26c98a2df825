!> run_lock: one run per folder for starcrash.x (README, "One run per folder").
!>
!> Before it writes anything, a run takes an exclusive OS lock (flock(2)) on starcrash.lock in
!> its folder, held by rank 0 for the whole run and naming the holder (host, pid, start time,
!> entry point). A second run in the same folder, through starcrash.x or `starcrash run`
!> (python/starcrash/runlock.py: the same file, the same flock, the same messages), is
!> refused in one line naming the running one, with exit code 2, and touches nothing. The
!> kernel drops the lock when the process dies (kill -9 included), so nothing stale remains;
!> the file itself is removed at exit. The protocol and the host+pid check used where OS
!> locks do not work are in fortran/run_lock.c.
module run_lock
  use, intrinsic :: iso_c_binding, only: c_int, c_char, c_null_char
  use mpi, only: MPI_Bcast, MPI_INTEGER, MPI_CHARACTER
  implicit none
  private

  public :: take_run_lock, release_run_lock

  !> The lock file, in the run folder (the current directory).
  character(len=*), parameter, public :: lock_file = 'starcrash.lock'

  interface
    function c_lock_acquire(path, entry, hostpid, info, info_len) bind(c, name='sc_lock_acquire') &
         result(r)
      import :: c_int, c_char
      character(kind=c_char), intent(in) :: path(*), entry(*)
      integer(c_int), value :: hostpid, info_len
      character(kind=c_char), intent(out) :: info(*)
      integer(c_int) :: r
    end function c_lock_acquire
    subroutine c_lock_release() bind(c, name='sc_lock_release')
    end subroutine c_lock_release
  end interface

contains

  !> Rank 0 of `fcomm` takes the lock (collective). ierr = 0: held, and `note` is a line for
  !> the log when an earlier run left the file behind (killed), '' otherwise; ierr = 2: refused,
  !> msg is the one-line reason naming starcrash.lock and the running holder.
  subroutine take_run_lock(fcomm, rank, entry, ierr, msg, note)
    integer, intent(in) :: fcomm, rank
    character(len=*), intent(in) :: entry
    integer, intent(out) :: ierr
    character(len=*), intent(out) :: msg, note
    integer, parameter :: nline = 1024
    character(kind=c_char) :: info(nline)
    character(len=nline) :: line
    character(len=16) :: mode
    integer :: r, k, st, mpierr
    integer(c_int) :: hostpid
    msg = ''
    note = ''
    ierr = 0
    if (rank == 0) then
      call get_environment_variable('STARCRASH_LOCK', mode, status=st)
      hostpid = 0
      if (st == 0 .and. trim(mode) == 'hostpid') hostpid = 1
      r = c_lock_acquire(lock_file//c_null_char, entry//c_null_char, hostpid, info, &
           int(nline, c_int))
      line = ''
      do k = 1, nline
        if (info(k) == c_null_char) exit
        line(k:k) = info(k)
      end do
      select case (r)
      case (0)
        if (len_trim(line) > 0) note = lock_file//': taking over from an earlier run that '// &
             'did not remove its lock file ('//trim(line)//'; killed?)'
      case (1)
        ierr = 2
        if (len_trim(line) == 0) line = 'its holder line is not written yet'
        msg = lock_file//': this folder is in use by another run ('//trim(line)// &
             '); wait for it to end, or run in another folder'
      case (2)
        ierr = 2
        msg = lock_file//': this folder is in use by a run on another host according to the '// &
             'lock file ('//trim(line)//'), which cannot be checked from here; delete '// &
             lock_file//' if that run has ended'
      case default
        ierr = 2
        msg = lock_file//': cannot take the lock of this folder: '//trim(line)
      end select
    end if
    call MPI_Bcast(ierr, 1, MPI_INTEGER, 0, fcomm, mpierr)
    call MPI_Bcast(msg, len(msg), MPI_CHARACTER, 0, fcomm, mpierr)
  end subroutine take_run_lock

  !> Remove starcrash.lock and drop the lock (rank 0; a no-op elsewhere and when not held).
  subroutine release_run_lock()
    call c_lock_release()
  end subroutine release_run_lock

end module run_lock
