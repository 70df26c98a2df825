!> random: RAN1, the uniform random numbers of the setups (spec §9.2, §11 P6).
!>
!> Park-Miller "minimal standard" generator (multiplier 16807, modulus 2**31-1,
!> Schrage's factorisation so nothing overflows int32) with a Bays-Durham shuffle
!> table of 32 entries. The shuffle table and the last output integer are module
!> state; the caller's seed variable IDUM carries the generator state between calls
!> and is updated in place. A call with IDUM <= 0 (or the first call ever)
!> reinitialises the table, so every setup starts its sequence with IDUM = -2391.
!>
!> The output is formed in float32 exactly as the original (P6): float32(iy) * 2**-31
!> (1/float32(2**31-1) is exactly 2**-31), capped at float32(1 - 1.2e-7). It is
!> returned as a real(dp) that holds that float32 value, so sequences match the
!> original bit for bit.
!>
!> Run-time parameters: none.
module random
  use kinds, only: dp, sp, i8
  implicit none
  private
  public :: ran1, ran1_reset

  integer, parameter :: ia = 16807
  integer, parameter :: im = 2147483647
  integer, parameter :: iq = 127773          !< im div ia
  integer, parameter :: ir = 2836            !< im mod ia
  integer, parameter :: ntab = 32
  integer, parameter :: ndiv = 67108864      !< 1 + (im-1) div ntab
  real(sp), parameter :: am = 1.0_sp / real(im, sp)   !< = 2**-31 exactly in float32
  real(sp), parameter :: rnmx = 1.0_sp - 1.2e-7_sp    !< = 0.99999988 in float32

  integer, save :: iv(ntab) = 0   !< shuffle table
  integer, save :: iy = 0         !< last output integer; 0 means "not initialised"

contains

  !> RAN1: next uniform deviate in (0, 1), a float32 value held in real(dp).
  !> idum: the seed/state variable; a value <= 0 restarts the sequence from
  !> max(-idum, 1) (spec §9.2 steps 1-4).
  function ran1(idum) result(r)
    integer, intent(inout) :: idum
    real(dp) :: r
    integer :: j
    integer(i8) :: s

    if (idum <= 0 .or. iy == 0) then
      ! max(-idum, 1) in int64 so that idum = -2**31 does not overflow; the
      ! Schrage step needs 0 < s < im.
      s = max(-int(idum, i8), 1_i8)
      s = mod(s, int(im, i8))
      if (s == 0) s = 1
      idum = int(s)
      ! NTAB+8 warm-up steps; the last NTAB fill the table from the top down.
      do j = 1, 8
        call schrage(idum)
      end do
      do j = ntab, 1, -1
        call schrage(idum)
        iv(j) = idum
      end do
      iy = iv(1)
    end if
    call schrage(idum)
    j = 1 + iy / ndiv
    iy = iv(j)
    iv(j) = idum
    r = real(min(am * real(iy, sp), rnmx), dp)
  end function ran1

  !> Forget the shuffle table, so that the next call initialises whatever its seed.
  subroutine ran1_reset()
    iv = 0
    iy = 0
  end subroutine ran1_reset

  !> One Park-Miller step s <- 16807 s mod (2**31 - 1) by Schrage's method.
  pure subroutine schrage(s)
    integer, intent(inout) :: s
    integer :: h
    h = s / iq
    s = ia * (s - h * iq) - ir * h
    if (s < 0) s = s + im
  end subroutine schrage

end module random
