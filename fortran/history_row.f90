!> history_row: one line of the ASCII history files that BIOUT (biout.sph, 7E14.6) and GWOUT
!> (gwdata.sph, 7E15.7) write (spec §10.3, §10.7). A |value| < 1e-99 is written as 0, so that
!> the E field keeps its exponent letter ('0.1E-99' would lose it). Rank 0 only calls it;
!> unit = -1 (no file open) writes nothing. Run-time parameters: none.
module history_row
  use kinds, only: dp
  implicit none
  private
  public :: write_row

contains

  !> Write vals on `unit` with the format fmt (e.g. '(7e14.6)') and flush; nothing for -1.
  subroutine write_row(unit, vals, fmt)
    integer,          intent(in) :: unit
    real(dp),         intent(in) :: vals(:)
    character(len=*), intent(in) :: fmt
    real(dp) :: shown(size(vals))
    if (unit == -1) return
    shown = vals
    where (abs(shown) < 1.0e-99_dp) shown = 0
    write(unit, fmt) shown
    flush(unit)
  end subroutine write_row

end module history_row
