!> history_io: the per-iteration diagnostics -- OUTPUT, ENOUT and the ASCII history
!> files energy.sph, com.sph, spin.sph (and the units of biout.sph, gwdata.sph).
!>
!> Implements spec §10.1 (OUTPUT), §10.2 (ENOUT) and the file handling of §8.7,
!> with §11 B19 reproduced (spin.sph), B20 (no star 2 for single stars, Gamma = 1
!> guarded), B21 (int64 neighbour sums), P2 (all sums in float64).
!>
!> Formats are those of the original (gfortran Ew.d): energy.sph (8E15.7),
!> com.sph (13E15.7), spin.sph (11E15.7), and the stdout block of ENOUT
!> (E10.4 fields, list-directed REAL*4 for the centre-of-mass lines). One
!> deviation: a value with |x| < 1e-99 (possible in float64, never in the
!> original's float32) is written as 0, because Ew.d drops the 'E' of a
!> three-digit exponent and the column would no longer parse as a number.
!>
!> MPI design: OUTPUT and ENOUT use no communication at all. Every rank holds the
!> full particle arrays (replicated data), so every rank may call them and then
!> computes the same VXS, XM2 and energies (in the same order, so bit-identical),
!> while only rank 0 writes files and stdout. Calling them on rank 0 alone, as the
!> original did, works too. The dumps go through dump_io (rank 0 writes). NOUT
!> is advanced on every rank that calls OUTPUT.
!>
!> The history files are written only while they are open (history_open on rank 0);
!> each write is flushed, so nothing is lost on a crash. A new run truncates them like
!> the original (§8.7); a restart continues them (sane B22): the lines up to the
!> restart time are kept, later ones (from iterations after the checkpoint) dropped.
!>
!> Timing (module timing): OUTPUT (ENOUT, BIOUT, GWOUT, DENSPLOT, DUOUT) and ENOUT count
!> as I/O (ph_io).
!>
!> Run-time parameters used: GAM, NGR, NRELAX, DTOUT, TF (params).
module history_io
  use, intrinsic :: iso_fortran_env, only: output_unit, int64
  use kinds, only: dp, sp
  use params, only: gam, ngr, nrelax, dtout, tf, quiet, nintvar, neos
  use state, only: npart, nleft, nit, nout, t, dt, omega2, x, y, z, vx, vy, vz, &
       vxdot, vydot, vzdot, am, hp, a, rho, grpot, nn, vxs, vys, vzs, xm2, ym2, zm2, nptm
  use parallel, only: is_root, abort_run
  use dump_io, only: duout
  use binary_output, only: biout
  use gw_output, only: gwout
  use density_plot, only: densplot, densplot_due
  use timing, only: timer_push, timer_pop, ph_io
  use point_masses, only: point_mass_energy
  implicit none
  private

  public :: history_open, history_close, output, enout

  !> Units of the history files on rank 0 (-1 when closed). biout.sph and gwdata.sph
  !> are written by BIOUT and GWOUT (§10.3, §10.7).
  integer, public, protected :: u_energy = -1, u_com = -1, u_spin = -1, u_biout = -1, &
       u_gwdata = -1

  !> Energies of the last ENOUT (§10.2), for the Python summary (every calling rank).
  real(dp), public, protected :: last_epot = 0, last_ekin = 0, last_eint = 0, &
       last_etot = 0, last_vir = 0, last_stot = 0, last_jtot = 0, last_rhomax = 0

  real(dp), parameter :: sqrt2 = 1.41421356237309504880_dp

contains

  !> Open energy.sph, com.sph, spin.sph, biout.sph and gwdata.sph on rank 0 (§8.7).
  !> A new run (no `restart_time`) truncates them like the original. A restart from a
  !> dump at time `restart_time` continues them (sane §11 B22): every complete line
  !> whose time (first column, compared at the precision it is written with) is <=
  !> restart_time is kept, the rest dropped, and new lines are appended; the kept part
  !> is rewritten through a temporary file and a rename, so a crash meanwhile leaves
  !> the old file. Without `ierr` an open failure ends the run with a one-line
  !> message naming the file.
  subroutine history_open(ierr, errmsg, restart_time)
    integer, intent(out), optional :: ierr
    character(len=*), intent(out), optional :: errmsg
    real(dp), intent(in), optional :: restart_time
    integer :: ios
    character(len=512) :: msg

    ios = 0
    msg = ''
    if (is_root()) then
      call history_close()
      ! columns and field width of each file (§10.2, §10.3, §10.7)
      call open_one('energy.sph', 8, 15, u_energy, ios, msg, restart_time)
      if (ios == 0) call open_one('com.sph', 13, 15, u_com, ios, msg, restart_time)
      if (ios == 0) call open_one('spin.sph', 11, 15, u_spin, ios, msg, restart_time)
      if (ios == 0) call open_one('biout.sph', 7, 14, u_biout, ios, msg, restart_time)
      if (ios == 0) call open_one('gwdata.sph', 7, 15, u_gwdata, ios, msg, restart_time)
      if (ios /= 0) call history_close()
    end if
    if (present(ierr)) then
      ierr = ios
      if (present(errmsg)) errmsg = msg
    else if (ios /= 0) then
      call abort_run(trim(msg), 2)
    end if
  end subroutine history_open

  !> Open one history file of `ncol` columns of Ew.d fields `width` wide (d = width-8):
  !> truncated, or with `restart_time` continued (see history_open).
  subroutine open_one(name, ncol, width, unit, ios, msg, restart_time)
    character(len=*), intent(in) :: name
    integer, intent(in) :: ncol, width
    integer, intent(out) :: unit, ios
    character(len=*), intent(out) :: msg
    real(dp), intent(in), optional :: restart_time
    character(len=256) :: iom
    logical :: exists

    exists = .false.
    if (present(restart_time)) inquire(file=name, exist=exists)
    if (exists) then
      call keep_until(name, ncol, width, restart_time, ios, msg)
      if (ios /= 0) then
        unit = -1
        return
      end if
      open(newunit=unit, file=name, status='old', position='append', action='write', &
           form='formatted', iostat=ios, iomsg=iom)
    else
      open(newunit=unit, file=name, status='replace', action='write', form='formatted', &
           iostat=ios, iomsg=iom)
    end if
    if (ios /= 0) then
      unit = -1
      msg = name//': cannot open for writing: '//trim(iom)
    end if
  end subroutine open_one

  !> Rewrite `name` keeping its complete lines (ncol fields of `width` characters)
  !> whose first column is <= tcut, where tcut is `tres` as written with the file's
  !> own Ew.d format and read back: a line written at the restart time itself is
  !> kept even when the 7-digit rounding went up. Through '.<name>.tmp' + rename.
  subroutine keep_until(name, ncol, width, tres, ios, msg)
    character(len=*), intent(in) :: name
    integer, intent(in) :: ncol, width
    real(dp), intent(in) :: tres
    integer, intent(out) :: ios
    character(len=*), intent(out) :: msg
    interface
      function c_rename(oldpath, newpath) bind(c, name='rename') result(r)
        use, intrinsic :: iso_c_binding, only: c_int, c_char
        character(kind=c_char), intent(in) :: oldpath(*), newpath(*)
        integer(c_int) :: r
      end function c_rename
    end interface
    character(len=16) :: fmt
    character(len=32) :: field
    character(len=1024) :: line
    character(len=256) :: iom
    character(len=:), allocatable :: tmpname
    real(dp) :: tcut, tline
    integer :: uin, uout, ios2, nkept, ndropped

    write(fmt, '(a,i0,a,i0,a)') '(e', width, '.', width - 8, ')'
    write(field, fmt) tres
    read(field, *) tcut
    tmpname = '.'//name//'.tmp'
    open(newunit=uin, file=name, status='old', action='read', form='formatted', &
         iostat=ios, iomsg=iom)
    if (ios /= 0) then
      msg = name//': cannot read it to continue it after the restart: '//trim(iom)
      return
    end if
    open(newunit=uout, file=tmpname, status='replace', action='write', form='formatted', &
         iostat=ios, iomsg=iom)
    if (ios /= 0) then
      close(uin)
      msg = name//': cannot create '//tmpname//': '//trim(iom)
      return
    end if
    nkept = 0
    ndropped = 0
    do
      read(uin, '(a)', iostat=ios2) line
      if (ios2 /= 0) exit
      tline = huge(1.0_dp)
      if (len_trim(line) == ncol * width) then
        read(line(1:width), *, iostat=ios2) tline
        if (ios2 /= 0) tline = huge(1.0_dp)
      end if
      if (tline <= tcut) then
        write(uout, '(a)', iostat=ios) trim(line)
        if (ios /= 0) exit
        nkept = nkept + 1
      else
        ndropped = ndropped + 1
      end if
    end do
    close(uin)
    if (ios == 0) then
      flush(uout, iostat=ios, iomsg=iom)
      close(uout, iostat=ios2)
    else
      close(uout, status='delete', iostat=ios2)
    end if
    if (ios /= 0) then
      msg = name//': cannot write '//tmpname//' (file left unchanged)'
      return
    end if
    if (c_rename(tmpname//char(0), name//char(0)) /= 0) then
      ios = 2
      msg = name//': cannot rename '//tmpname//' over it (file left unchanged)'
      return
    end if
    if (ndropped > 0 .and. .not. quiet) write(output_unit, '(a,a,i0,a,i0,a)') ' RESTART: ', &
         name//' continued: ', nkept, ' lines kept, ', ndropped, ' after the restart time dropped'
  end subroutine keep_until

  !> Close the history files (no-op for those not open).
  subroutine history_close()
    call close_one(u_energy)
    call close_one(u_com)
    call close_one(u_spin)
    call close_one(u_biout)
    call close_one(u_gwdata)
  end subroutine history_close

  subroutine close_one(unit)
    integer, intent(inout) :: unit
    integer :: ios
    if (unit /= -1) close(unit, iostat=ios)
    unit = -1
  end subroutine close_one

  !> OUTPUT (§10.1), every iteration after CHECKPT: synchronise the velocities, ENOUT,
  !> then an outNNN.sph dump when due (DTOUT > 0: by time, DTOUT < 0: every
  !> INT(|DTOUT|) iterations, DTOUT = 0: never; always at T >= TF).
  subroutine output()
    logical :: due

    if (npart < 1) return
    call timer_push(ph_io)
    ! Velocity at the position time: v runs half a step ahead (leapfrog, §8.2).
    vxs = vx - 0.5_dp * dt * vxdot
    vys = vy - 0.5_dp * dt * vydot
    vzs = vz - 0.5_dp * dt * vzdot

    call enout()
    ! BIOUT and GWOUT (§10.3, §10.7) only in the dynamical phase
    if (nrelax == 0) then
      call biout(u_biout)
      call gwout(u_gwdata)
    end if

    if (densplot_due()) call densplot()   ! DENSPLOT (§10.8), every NDENSPLOT iterations
    due = .false.
    if (dtout > 0) then
      due = (t >= real(nout, dp) * dtout .or. t >= tf)
    else if (dtout < 0) then
      due = (nit >= nout * int(abs(dtout)) .or. t >= tf)
    end if
    if (due) then
      ! NOUT starts at 0, so out000.sph holds the state after the first step (B23).
      call duout()
      nout = nout + 1
    end if
    call timer_pop()
  end subroutine output

  !> ENOUT (§10.2): per-star and system centre of mass, spins, energies and extremes;
  !> writes com.sph, spin.sph, energy.sph and the stdout block (rank 0).
  !> On entry VXS holds the synchronised velocity; on exit VXS is relative to the
  !> system COM velocity (plus the frame rotation when NRELAX > 0) and XM2 = x - R.
  subroutine enout()
    real(dp) :: ms(2), cs(3,2), vs(3,2), js(3,2), jps(2), jms(2)
    real(dp) :: mtot, rcm(3), vcm(3), jvec(3), box(6), om, gm1
    real(dp) :: ekin, eint, stot, epot, etot, vir, vcmabs, jtot, pdv, wptm, kptm
    real(dp) :: xp, yp, zp, vxp, vyp, vzp, xpl, xmi, vpl, vmi
    real(dp) :: rhomin, rhomax, amin, amax, hmn, hmx
    integer :: irhomin, irhomax, iamin, iamax, ihmin, ihmax
    integer(int64) :: nnsum, nnsq
    integer :: nstar, s, i, i1, i2, navg, nsig, nnmn, nnmx
    logical :: first

    if (npart < 1) return

    ! --- per star: mass, COM and COM velocity (from VXS); star 2 only for binaries (B20)
    nstar = 1
    if (nleft < npart) nstar = 2
    ms = 0; cs = 0; vs = 0; js = 0; jps = 0; jms = 0
    do s = 1, nstar
      call star_range(s, i1, i2)
      do i = i1, i2
        ms(s) = ms(s) + am(i)
        cs(:, s) = cs(:, s) + am(i) * [x(i), y(i), z(i)]
        vs(:, s) = vs(:, s) + am(i) * [vxs(i), vys(i), vzs(i)]
      end do
      if (ms(s) > 0) then
        cs(:, s) = cs(:, s) / ms(s)
        vs(:, s) = vs(:, s) / ms(s)
      end if
    end do

    ! --- spin of each star about its own COM. B19, reproduced: the original uses the
    ! unsynchronised leapfrog VX (half a step ahead) minus the V_s obtained from the
    ! synchronised VXS. J_m = J.(1,-1,0)/sqrt2 and J_p = -J.(1,1,0)/sqrt2 (§10.2).
    do s = 1, nstar
      call star_range(s, i1, i2)
      do i = i1, i2
        xp = x(i) - cs(1, s); yp = y(i) - cs(2, s); zp = z(i) - cs(3, s)
        vxp = vx(i) - vs(1, s); vyp = vy(i) - vs(2, s); vzp = vz(i) - vs(3, s)
        js(1, s) = js(1, s) + am(i) * (yp * vzp - zp * vyp)
        js(2, s) = js(2, s) + am(i) * (zp * vxp - xp * vzp)
        js(3, s) = js(3, s) + am(i) * (xp * vyp - yp * vxp)
        xpl = (xp + yp) / sqrt2; vpl = (vxp + vyp) / sqrt2
        xmi = (xp - yp) / sqrt2; vmi = (vxp - vyp) / sqrt2
        jms(s) = jms(s) + am(i) * (xpl * vzp - zp * vpl)
        jps(s) = jps(s) + am(i) * (xmi * vzp - zp * vmi)
      end do
    end do

    if (is_root() .and. .not. quiet) then
      ! List-directed REAL*4, as the original prints them.
      write(output_unit, *) 'Center of Mass-1, x:', real(cs(:, 1), sp)
      write(output_unit, *) 'Center of mass-1, V (w/o omega):', real(vs(:, 1), sp)
      if (nstar == 2) then
        write(output_unit, *) 'Center of Mass-2, x:', real(cs(:, 2), sp)
        write(output_unit, *) 'Center of mass-2, V (w/o omega):', real(vs(:, 2), sp)
      end if
    end if

    ! --- whole system: bounding box, mass, COM R and COM velocity V (from VXS)
    box = [minval(x(1:npart)), maxval(x(1:npart)), minval(y(1:npart)), maxval(y(1:npart)), &
         minval(z(1:npart)), maxval(z(1:npart))]
    mtot = 0; rcm = 0; vcm = 0
    do i = 1, npart
      mtot = mtot + am(i)
      rcm = rcm + am(i) * [x(i), y(i), z(i)]
      vcm = vcm + am(i) * [vxs(i), vys(i), vzs(i)]
    end do
    if (mtot > 0) then
      rcm = rcm / mtot
      vcm = vcm / mtot
    end if
    if (is_root() .and. .not. quiet) then
      write(output_unit, *) 'Center of Mass, x:', real(rcm, sp), 'V:', real(vcm, sp)
    end if

    ! --- COM frame; in the rotating frame of a relaxation add the frame rotation back
    om = 0
    if (nrelax > 0) om = sqrt(max(omega2, 0.0_dp))
    jvec = 0
    ekin = 0
    do i = 1, npart
      vxs(i) = vxs(i) - vcm(1) - om * y(i)
      vys(i) = vys(i) - vcm(2) + om * x(i)
      vzs(i) = vzs(i) - vcm(3)
      xm2(i) = x(i) - rcm(1)
      ym2(i) = y(i) - rcm(2)
      zm2(i) = z(i) - rcm(3)
      jvec(1) = jvec(1) + am(i) * (ym2(i) * vzs(i) - zm2(i) * vys(i))
      jvec(2) = jvec(2) + am(i) * (zm2(i) * vxs(i) - xm2(i) * vzs(i))
      jvec(3) = jvec(3) + am(i) * (xm2(i) * vys(i) - ym2(i) * vxs(i))
      ekin = ekin + am(i) * (vxs(i)**2 + vys(i)**2 + vzs(i)**2)
    end do
    ekin = 0.5_dp * ekin
    if (nptm > 0) then
      call point_mass_energy(0.5_dp * dt, wptm, kptm)
      ekin = ekin + kptm
    end if
    vcmabs = norm2(vcm)
    jtot = norm2(jvec)

    ! --- internal energy and entropy over the particles on the neighbour grid.
    ! B20: Gamma = 1 (isothermal) has no finite E_int = sum m A rho^(G-1)/(G-1) nor
    ! S_tot; both are reported as 0 instead of Inf/NaN.
    gm1 = gam - 1.0_dp
    eint = 0
    stot = 0
    pdv = 0
    if (nintvar == 2) then
      call energy_and_entropy(eint, stot, pdv)
    else if (abs(gm1) > epsilon(1.0_dp)) then
      do i = 1, npart
        if (nn(i) == 0) cycle
        if (gm1 == 1.0_dp) then
          eint = eint + am(i) * a(i) * rho(i)   ! GAM = 2: rho^1 is rho, the same bits, no pow
        else
          eint = eint + am(i) * a(i) * rho(i)**gm1
        end if
        stot = stot + am(i) * log((a(i) + 1.0e-10_dp) / gm1)
      end do
      eint = eint / gm1
      stot = stot / gm1
    end if
    epot = 0
    if (ngr /= 0) then
      do i = 1, npart
        epot = epot + am(i) * grpot(i)
      end do
      epot = 0.5_dp * epot
      if (nptm > 0) epot = epot + wptm   ! GRPOT of the gas holds the other half (point_masses)
    end if
    etot = epot + ekin + eint
    if (nintvar == 2) then
      vir = 3.0_dp * pdv + epot + 2.0_dp * ekin   ! the EOS's own sum m P/rho
    else
      vir = 3.0_dp * gm1 * eint + epot + 2.0_dp * ekin
    end if

    ! --- neighbour statistics as in NENE (§3.1 step 7), int64 sums (B21)
    nnsum = 0
    nnsq = 0
    do i = 1, npart
      nnsum = nnsum + nn(i)
      nnsq = nnsq + int(nn(i), int64)**2
    end do
    navg = int(nnsum / npart)
    nsig = int(sqrt(max(0.0_dp, real(nnsq, dp) / npart - real(navg, dp)**2)))
    nnmn = minval(nn(1:npart))
    nnmx = maxval(nn(1:npart))

    ! --- extremes over NN /= 0 (first occurrence wins ties)
    first = .true.
    irhomin = 0; irhomax = 0; iamin = 0; iamax = 0; ihmin = 0; ihmax = 0
    rhomin = 0; rhomax = 0; amin = 0; amax = 0; hmn = 0; hmx = 0
    do i = 1, npart
      if (nn(i) == 0) cycle
      if (first) then
        first = .false.
        irhomin = i; irhomax = i; iamin = i; iamax = i; ihmin = i; ihmax = i
        rhomin = rho(i); rhomax = rho(i); amin = a(i); amax = a(i); hmn = hp(i); hmx = hp(i)
        cycle
      end if
      if (rho(i) < rhomin) then; rhomin = rho(i); irhomin = i; end if
      if (rho(i) > rhomax) then; rhomax = rho(i); irhomax = i; end if
      if (a(i) < amin) then; amin = a(i); iamin = i; end if
      if (a(i) > amax) then; amax = a(i); iamax = i; end if
      if (hp(i) < hmn) then; hmn = hp(i); ihmin = i; end if
      if (hp(i) > hmx) then; hmx = hp(i); ihmax = i; end if
    end do

    last_epot = epot; last_ekin = ekin; last_eint = eint; last_etot = etot
    last_vir = vir; last_stot = stot; last_jtot = jtot; last_rhomax = rhomax

    if (.not. is_root()) return

    if (.not. quiet) call print_block()

    if (u_com /= -1) then
      write(u_com, '(13e15.7)') safe([t, cs(:, 1), vs(:, 1), cs(:, 2), vs(:, 2)])
      flush(u_com)
    end if
    if (u_spin /= -1) then
      write(u_spin, '(11e15.7)') safe([t, js(:, 1), jps(1), jms(1), js(:, 2), jps(2), jms(2)])
      flush(u_spin)
    end if
    if (u_energy /= -1) then
      write(u_energy, '(8e15.7)') safe([t, epot, ekin, eint, etot, stot, jtot, rhomax])
      flush(u_energy)
    end if

  contains

    subroutine star_range(s, lo, hi)
      integer, intent(in) :: s
      integer, intent(out) :: lo, hi
      if (s == 1) then
        lo = 1
        hi = nleft
      else
        lo = nleft + 1
        hi = npart
      end if
    end subroutine star_range

    !> The stdout block, in the layout of the original (reference log.txt).
    subroutine print_block()
      character(len=16) :: itstr
      if (nit >= 0 .and. nit <= 99999) then
        write(itstr, '(i5)') nit
      else
        write(itstr, '(i0)') nit
      end if
      write(output_unit, '(/,a,a,a,f10.4)') ' OUTPUT: end of iteration', trim(itstr), &
           '         time=', t
      write(output_unit, '(a,e10.4,a,e10.4)') '   System box= ', box(1), '< x <', box(2)
      write(output_unit, '(a,e10.4,a,e10.4)') '               ', box(3), '< y <', box(4)
      write(output_unit, '(a,e10.4,a,e10.4)') '               ', box(5), '< z <', box(6)
      write(output_unit, '(a,e10.4,a,e10.4,a,e10.4,a,e10.4)') '   Energies: W=', epot, &
           ' T=', ekin, ' U=', eint, ' vir=', vir
      write(output_unit, '(a,e10.4,a,e10.4,a,e10.4,a,e10.4)') '     Etot=', etot, &
           ' Stot=', stot, ' Vcm=', vcmabs, ' Jtot=', jtot
      write(output_unit, '(a,i4,a,i4,a,i4,a,i4)') '   Neighbors: avr=', navg, ' sig=', nsig, &
           '  min=', nnmn, ' max=', nnmx
      call extreme_line('   Density: rhomin=', rhomin, irhomin)
      call extreme_line('            rhomax=', rhomax, irhomax)
      call extreme_line('   Entropy: Amin=', amin, iamin)
      call extreme_line('            Amax=', amax, iamax)
      call extreme_line('   Smoothing: hmin=', hmn, ihmin)
      call extreme_line('              hmax=', hmx, ihmax)
      flush(output_unit)
    end subroutine print_block

    subroutine extreme_line(label, val, idx)
      character(len=*), intent(in) :: label
      real(dp), intent(in) :: val
      integer, intent(in) :: idx
      real(dp) :: pos(3)
      pos = 0
      if (idx > 0) pos = [x(idx), y(idx), z(idx)]
      write(output_unit, '(a,e10.4,a,e10.4,a,e10.4,a,e10.4,a)') label, val, ' at (', pos(1), &
           ',', pos(2), ',', pos(3), ')'
    end subroutine extreme_line

  end subroutine enout

  !> NINTVAR = 2 (A holds u): E_int = sum m u, pv = sum m P/rho (the virial column's 3 int P dV)
  !> and the entropy column sum m s over the particles on the neighbour grid, s = ln(A/(GAM-1))/(GAM-1) with A = (GAM-1) u rho^(1-GAM) as for
  !> NINTVAR = 1 (NEOS = 0), or the specific entropy of gas + radiation (NEOS = 1, module eos:
  !> (k/(mu m_u)) ln(T^(3/2)/rho) + (4/3) a T^3/rho, code units per kelvin).
  subroutine energy_and_entropy(eint, stot, pv)
    use state, only: molweight, por2
    use eos, only: temperature, gas_rad_entropy, gas_constant, radiation_constant
    real(dp), intent(out) :: eint, stot, pv
    integer :: i
    real(dp) :: gm1, rg, ar
    gm1 = gam - 1.0_dp
    eint = 0
    stot = 0
    pv = 0
    rg = gas_constant(); ar = radiation_constant()
    do i = 1, npart
      if (nn(i) == 0) cycle
      eint = eint + am(i) * a(i)
      pv = pv + am(i) * por2(i) * rho(i)
      if (neos == 1) then
        stot = stot + am(i) * gas_rad_entropy(rho(i), temperature(i), molweight(i), rg, ar)
      else
        stot = stot + am(i) * log(a(i) * rho(i)**(-gm1)) / gm1   ! ln(A/(GAM-1)) = ln(u rho^(1-GAM))
      end if
    end do
  end subroutine energy_and_entropy

  !> Values written to the ASCII history files: |x| < 1e-99 becomes 0 so that the
  !> Ew.d field keeps its 'E' (see the module header).
  elemental real(dp) function safe(v)
    real(dp), intent(in) :: v
    if (abs(v) < 1.0e-99_dp) then
      safe = 0
    else
      safe = v
    end if
  end function safe

end module history_io
