!> kinds: numeric kinds and constants shared by every module of the starcrash core.
!>
!> The core works in double precision throughout (spec, project rules); the
!> legacy single-precision layout only survives in the dump files (dump_io).
module kinds
  use, intrinsic :: iso_fortran_env, only: real32, real64, int32, int64
  implicit none
  private
  public :: dp, sp, i4, i8, pi, fourpi

  integer, parameter :: dp = real64
  integer, parameter :: sp = real32
  integer, parameter :: i4 = int32
  integer, parameter :: i8 = int64

  real(dp), parameter :: pi = 3.14159265358979323846_dp
  real(dp), parameter :: fourpi = 4.0_dp * pi
end module kinds
