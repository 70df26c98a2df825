!> api: the f2py surface of the core (module starcrash._core), plain external
!> subroutines with scalar and explicit-shape arguments. The communicator is a
!> Fortran handle (mpi4py: comm.py2f()).
!>
!> Run control:  sc_set_input, sc_check_input, sc_start, sc_step, sc_finish, sc_energies,
!>               sc_write_start_dump, sc_write_dump
!> State access: sc_npart, sc_get_particles, sc_get_gravity, sc_load_particles, sc_particle_order,
!>               sc_set_accelerations
!> Pieces for tests: sc_kernel, sc_tables, sc_nene, sc_rhos, sc_nene_rhos, sc_hydro, sc_adots,
!>               sc_viscosity_fields, sc_av_switch, sc_gradh_tolerance, sc_adjust
!> Timing:       sc_timers, sc_timers_config, sc_timers_reset, sc_timers_report
!> Build:        sc_build_info

!> Set every run parameter (the &INPUT namelist plus the run-time sizes).
subroutine sc_set_input(tf, dtout, gam, n, nnopt, nav, alpha, beta, eta2, ngr, &
     xgrmin, xgrmax, ygrmin, ygrmax, zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, hmin, hmax, &
     nrelax, trelax, sep0, qdar, amns, rns, rp, vpeak, treloff, ngravrad, sol, &
     ngrav, nnmax, nitch, dumpbytes, gravself, checkmin, ndensplot, particleorder, nkernel, cn, &
     ngradh, neos, nintvar, meanmu, munit, runit, profilefile, stellarevolutioncodetype, &
     densityexponent, mco, hco, e0, quiet)
  use kinds, only: dp
  use params, only: p_tf => tf, p_dtout => dtout, p_gam => gam, p_n => n_input, p_nnopt => nnopt, &
       p_nav => nav, p_alpha => alpha, p_beta => beta, p_eta2 => eta2, p_ngr => ngr, &
       p_xgrmin => xgrmin, p_xgrmax => xgrmax, p_ygrmin => ygrmin, p_ygrmax => ygrmax, &
       p_zgrmin => zgrmin, p_zgrmax => zgrmax, p_xgrlim => xgrlim, p_ygrlim => ygrlim, &
       p_zgrlim => zgrlim, p_hmin => hmin, p_hmax => hmax, p_nrelax => nrelax, p_trelax => trelax, &
       p_sep0 => sep0, p_qdar => qdar, p_amns => amns, p_rns => rns, p_rp => rp, p_vpeak => vpeak, &
       p_treloff => treloff, p_ngravrad => ngravrad, p_sol => sol, p_ngrav => ngrav, &
       p_nnmax => nnmax, p_nitch => nitch, p_dumpbytes => dumpbytes, p_gravself => gravself, &
       p_quiet => quiet, p_checkmin => checkmin, p_ndensplot => ndensplot, p_nkernel => nkernel, &
       p_cn => cn, p_ngradh => ngradh, p_neos => neos, p_nintvar => nintvar, p_munit => munit, &
       p_runit => runit, p_meanmu => meanmu, p_profilefile => profilefile, &
       p_secode => stellarevolutioncodetype, p_densityexponent => densityexponent, &
       p_mco => mco, p_hco => hco, p_e0 => e0, &
       p_particleorder => particleorder
  implicit none
  real(dp), intent(in) :: tf, dtout, gam, alpha, beta, eta2, xgrmin, xgrmax, ygrmin, ygrmax, &
       zgrmin, zgrmax, xgrlim, ygrlim, zgrlim, hmin, hmax, trelax, sep0, qdar, amns, rns, rp, &
       vpeak, treloff, sol, checkmin, cn, meanmu, munit, runit, densityexponent, mco, hco, e0
  integer, intent(in) :: n, nnopt, nav, ngr, nrelax, ngravrad, ngrav, nnmax, nitch, dumpbytes, &
       gravself, ndensplot, nkernel, ngradh, neos, nintvar, stellarevolutioncodetype, &
       particleorder, quiet
  character(len=*), intent(in) :: profilefile
  p_tf = tf; p_dtout = dtout; p_gam = gam; p_n = n; p_nnopt = nnopt; p_nav = nav
  p_alpha = alpha; p_beta = beta; p_eta2 = eta2; p_ngr = ngr
  p_xgrmin = xgrmin; p_xgrmax = xgrmax; p_ygrmin = ygrmin; p_ygrmax = ygrmax
  p_zgrmin = zgrmin; p_zgrmax = zgrmax; p_xgrlim = xgrlim; p_ygrlim = ygrlim; p_zgrlim = zgrlim
  p_hmin = hmin; p_hmax = hmax; p_nrelax = nrelax; p_trelax = trelax; p_sep0 = sep0
  p_qdar = qdar; p_amns = amns; p_rns = rns; p_rp = rp; p_vpeak = vpeak; p_treloff = treloff
  p_ngravrad = ngravrad; p_sol = sol; p_ngrav = ngrav; p_nnmax = nnmax; p_nitch = nitch
  p_dumpbytes = dumpbytes; p_gravself = gravself; p_quiet = (quiet /= 0)
  p_checkmin = checkmin; p_ndensplot = ndensplot; p_nkernel = nkernel; p_cn = cn
  p_ngradh = ngradh; p_neos = neos; p_nintvar = nintvar; p_munit = munit; p_runit = runit
  p_meanmu = meanmu; p_profilefile = profilefile; p_secode = stellarevolutioncodetype
  p_densityexponent = densityexponent; p_mco = mco; p_hco = hco; p_e0 = e0
  p_particleorder = particleorder
end subroutine sc_set_input

!> The core's own check of the parameters (the same as starcrash.x applies).
subroutine sc_check_input(source, need_polytrope, ierr, errmsg)
  use params, only: check_input
  implicit none
  character(len=*), intent(in) :: source
  integer, intent(in) :: need_polytrope
  integer, intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(out) ierr, errmsg
  call check_input(source, need_polytrope /= 0, ierr, errmsg)
end subroutine sc_check_input

!> INIT: code = INAME for a new run (restart_file = ''), or continue from restart_file.
subroutine sc_start(fcomm, code, restart_file, ierr, errmsg)
  use driver, only: driver_start
  implicit none
  integer, intent(in) :: fcomm
  character(len=*), intent(in) :: code, restart_file
  integer, intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(out) ierr, errmsg
  call driver_start(fcomm, code, restart_file, ierr, errmsg)
end subroutine sc_start

!> One iteration; done = 1 once T >= TF.
subroutine sc_step(done, t, dt, nit)
  use kinds, only: dp
  use driver, only: driver_step
  use state, only: s_t => t, s_dt => dt, s_nit => nit
  implicit none
  integer, intent(out) :: done, nit
  real(dp), intent(out) :: t, dt
  !f2py intent(out) done, t, dt, nit
  logical :: fin
  call driver_step(fin)
  done = merge(1, 0, fin)
  t = s_t; dt = s_dt; nit = s_nit
end subroutine sc_step

subroutine sc_finish()
  use driver, only: driver_finish
  implicit none
  call driver_finish()
end subroutine sc_finish

!> Energies of the last OUTPUT (ENOUT): W, T, U, E and the virial sum.
subroutine sc_energies(epot, ekin, eint, etot, vir)
  use kinds, only: dp
  use history_io, only: last_epot, last_ekin, last_eint, last_etot, last_vir
  implicit none
  real(dp), intent(out) :: epot, ekin, eint, etot, vir
  !f2py intent(out) epot, ekin, eint, etot, vir
  epot = last_epot; ekin = last_ekin; eint = last_eint; etot = last_etot; vir = last_vir
end subroutine sc_energies

subroutine sc_npart(n, nleft)
  use state, only: npart, s_nleft => nleft
  implicit none
  integer, intent(out) :: n, nleft
  !f2py intent(out) n, nleft
  n = npart; nleft = s_nleft
end subroutine sc_npart

!> Set the accelerations of the state (VXDOT, VYDOT, VZDOT: what the next step starts from).
subroutine sc_set_accelerations(n, ax, ay, az)
  use kinds, only: dp
  use state, only: vxdot, vydot, vzdot, store_in_user_order
  implicit none
  integer, intent(in) :: n
  real(dp), intent(in), dimension(n) :: ax, ay, az
  call store_in_user_order(ax, vxdot); call store_in_user_order(ay, vydot)
  call store_in_user_order(az, vzdot)
end subroutine sc_set_accelerations

!> The self-gravity acceleration of the last QGRAV (GX, GY, GZ; zeros with NGR = 0).
subroutine sc_get_gravity(n, gx, gy, gz)
  use kinds, only: dp
  use state, only: sgx => gx, sgy => gy, sgz => gz, in_user_order
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out), dimension(n) :: gx, gy, gz
  !f2py intent(out) gx, gy, gz
  gx = in_user_order(sgx, n); gy = in_user_order(sgy, n); gz = in_user_order(sgz, n)
end subroutine sc_get_gravity

!> Copy of the particle state (arrays of length n = current N).
subroutine sc_get_particles(n, x, y, z, vx, vy, vz, am, hp, a, rho, vxdot, vydot, vzdot, grpot, nn)
  use kinds, only: dp
  use state, only: sx => x, sy => y, sz => z, svx => vx, svy => vy, svz => vz, sam => am, &
       shp => hp, sa => a, srho => rho, sax => vxdot, say => vydot, saz => vzdot, &
       spot => grpot, snn => nn, in_user_order
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out), dimension(n) :: x, y, z, vx, vy, vz, am, hp, a, rho, vxdot, vydot, vzdot, grpot
  integer, intent(out) :: nn(n)
  !f2py intent(out) x, y, z, vx, vy, vz, am, hp, a, rho, vxdot, vydot, vzdot, grpot, nn
  x = in_user_order(sx, n); y = in_user_order(sy, n); z = in_user_order(sz, n)
  vx = in_user_order(svx, n); vy = in_user_order(svy, n); vz = in_user_order(svz, n)
  am = in_user_order(sam, n); hp = in_user_order(shp, n); a = in_user_order(sa, n)
  rho = in_user_order(srho, n); vxdot = in_user_order(sax, n); vydot = in_user_order(say, n)
  vzdot = in_user_order(saz, n); grpot = in_user_order(spot, n); nn = in_user_order(snn, n)
end subroutine sc_get_particles

!> Put n particles into the state (for tests and Python-built initial conditions). With
!> NEOS = 1 every particle gets the mean molecular weight MEANMU.
subroutine sc_load_particles(fcomm, n, x, y, z, vx, vy, vz, am, hp, a)
  use kinds, only: dp
  use params, only: neos, meanmu
  use state, only: ensure_molweight, allocate_state, sx => x, sy => y, sz => z, svx => vx, svy => vy, svz => vz, &
       sam => am, shp => hp, sa => a, sux => ux, suy => uy, suz => uz, nleft, st => t, sdt => dt
  use parallel, only: parallel_init, gravquant
  use kernel, only: tabulinit
  implicit none
  integer, intent(in) :: fcomm, n
  real(dp), intent(in), dimension(n) :: x, y, z, vx, vy, vz, am, hp, a
  call parallel_init(fcomm)
  call tabulinit()
  call allocate_state(n)
  sx = x; sy = y; sz = z; svx = vx; svy = vy; svz = vz; sux = vx; suy = vy; suz = vz
  sam = am; shp = hp; sa = a
  nleft = n
  st = 0; sdt = 0   ! no step taken yet (the NAV = 4 switch and the KDK resync read DT)
  if (neos == 1) call ensure_molweight(meanmu)
  call gravquant(n)
end subroutine sc_load_particles

!> Analytic kernel W(u) and DW(u) = W'(u)/u of NKERNEL = nk (0 cubic spline, the default;
!> 1 Wendland C6; 2 Wendland C4), as the pair loops evaluate them.
subroutine sc_kernel(n, u, wv, dwv, nk)
  use kinds, only: dp
  use kernel, only: kernel_w, kernel_dw
  implicit none
  integer, intent(in) :: n, nk
  real(dp), intent(in) :: u(n)
  real(dp), intent(out) :: wv(n), dwv(n)
  !f2py intent(out) wv, dwv
  !f2py integer optional, intent(in) :: nk = 0
  wv = kernel_w(nk, u); dwv = kernel_dw(nk, u)
end subroutine sc_kernel

!> TABULINIT tables and CTAB.
subroutine sc_tables(ntab, wt, dwt, ctab)
  use kinds, only: dp
  use kernel, only: tabulinit, wtab, dwtab, k_ntab => ntab, k_ctab => ctab
  implicit none
  integer, intent(in) :: ntab
  real(dp), intent(out) :: wt(ntab), dwt(ntab), ctab
  !f2py intent(out) wt, dwt, ctab
  call tabulinit()
  wt = wtab(1:min(ntab, k_ntab)); dwt = dwtab(1:min(ntab, k_ntab)); ctab = k_ctab
end subroutine sc_tables

!> NENE on the loaded particles; the lists of this rank's owners as a dense
!> (maxnb, n) table of global indices (0-padded), and NN of every particle.
subroutine sc_nene(n, maxnb, nn, lists)
  use state, only: snn => nn, in_user_order, user_number
  use parallel, only: n_lower, n_upper
  use neighbours, only: nene, nbr_start, nbr_end, nbr_list
  implicit none
  integer, intent(in) :: n, maxnb
  integer, intent(out) :: nn(n), lists(maxnb, n)
  !f2py intent(out) nn, lists
  integer :: i, ii, k, c
  call nene(.false.)
  nn = in_user_order(snn, n)
  lists = 0
  do i = n_lower, n_upper
    ii = i - n_lower + 1
    k = min(maxnb, nbr_end(ii) - nbr_start(ii) + 1)
    do c = 1, k
      lists(c, user_number(i)) = user_number(nbr_list(nbr_start(ii) + c - 1))
    end do
  end do
end subroutine sc_nene

!> RHOS on the current lists.
subroutine sc_rhos(n, rho, por2)
  use kinds, only: dp
  use state, only: srho => rho, spor2 => por2, in_user_order
  use density, only: rhos
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out) :: rho(n), por2(n)
  !f2py intent(out) rho, por2
  call rhos()
  rho = in_user_order(srho, n); por2 = in_user_order(spor2, n)
end subroutine sc_rhos

!> Hydrodynamic accelerations on the current lists and densities.
subroutine sc_hydro(n, ax, ay, az)
  use kinds, only: dp
  use state, only: vxdot, vydot, vzdot, in_user_order
  use forces, only: hydro_accelerations
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out) :: ax(n), ay(n), az(n)
  !f2py intent(out) ax, ay, az
  call hydro_accelerations()
  ax = in_user_order(vxdot, n); ay = in_user_order(vydot, n); az = in_user_order(vzdot, n)
end subroutine sc_hydro

!> NENE and the density of every iteration (density%nene_rhos: with NGRADH = 1 the joint
!> h-density solve of module gradh) on the loaded particles; returns h, rho, NN and, for
!> NGRADH = 1, psi = (h/(3 n Omega)) d rho/d h (zeros otherwise).
subroutine sc_nene_rhos(n, hp, rho, nn, psi)
  use kinds, only: dp
  use params, only: ngradh
  use state, only: shp => hp, srho => rho, snn => nn, in_user_order
  use density, only: nene_rhos
  use gradh, only: gpsi => psi
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out) :: hp(n), rho(n), psi(n)
  integer, intent(out) :: nn(n)
  !f2py intent(out) hp, rho, nn, psi
  call nene_rhos(.false.)
  hp = in_user_order(shp, n); rho = in_user_order(srho, n); nn = in_user_order(snn, n)
  psi = 0
  if (ngradh == 1) psi = in_user_order(gpsi, n)
end subroutine sc_nene_rhos

!> The Cullen-Dehnen switch (NAV = 4, module viscosity) on the current lists and densities:
!> start = 1 resets alpha_i to ALPHA (LFSTART); then the switch's velocity gradients and one
!> switch update for a step of length dtstep. Returns alpha_i, div v, |curl v| and d(div v)/dt.
subroutine sc_av_switch(n, start, dtstep, alpha_i, dv, cv, ddv)
  use kinds, only: dp
  use state, only: alphaav, divv, curlv, in_user_order
  use viscosity, only: switch_gradients, switch_start, switch_update, ddivv
  implicit none
  integer, intent(in) :: n, start
  real(dp), intent(in) :: dtstep
  real(dp), intent(out) :: alpha_i(n), dv(n), cv(n), ddv(n)
  !f2py intent(out) alpha_i, dv, cv, ddv
  if (start /= 0) call switch_start()
  call switch_gradients()
  call switch_update(dtstep)
  alpha_i = in_user_order(alphaav, n); dv = in_user_order(divv, n)
  cv = in_user_order(curlv, n); ddv = in_user_order(ddivv, n)
end subroutine sc_av_switch

!> The relative tolerance of the NGRADH = 1 h-density solve on the neighbour number (module
!> gradh, default 1e-6); tol <= 0 restores the default. For tests.
subroutine sc_gradh_tolerance(tol)
  use kinds, only: dp
  use gradh, only: h_tolerance
  implicit none
  real(dp), intent(in) :: tol
  if (tol > 0) then
    h_tolerance = tol
  else
    h_tolerance = 1.0e-6_dp
  end if
end subroutine sc_gradh_tolerance

!> ADJUST on the current NN; returns the new h.
subroutine sc_adjust(n, hp)
  use kinds, only: dp
  use state, only: shp => hp, in_user_order
  use neighbours, only: adjust
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out) :: hp(n)
  !f2py intent(out) hp
  call adjust()
  hp = in_user_order(shp, n)
end subroutine sc_adjust

!> Start from the loaded particles (sc_load_particles) without running: LFSTART
!> (forces at t = 0 and the first half kick), then write the state as a legacy
!> dump `filename` with DUMPBYTES reals, ready for starcrash.x as restart.sph.
subroutine sc_write_start_dump(fcomm, filename, ierr, errmsg)
  use params, only: dumpbytes
  use driver, only: driver_start
  use dump_io, only: dump
  implicit none
  integer, intent(in) :: fcomm
  character(len=*), intent(in) :: filename
  integer, intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(out) ierr, errmsg
  call driver_start(fcomm, 'arr', '', ierr, errmsg, open_history=.false.)
  if (ierr /= 0) return
  call dump(filename, dumpbytes, ierr, errmsg)
end subroutine sc_write_start_dump

!> Write the current state as a dump `filename` (DUMPBYTES reals), e.g. restart.sph on Ctrl-C.
subroutine sc_write_dump(filename, ierr, errmsg)
  use params, only: dumpbytes
  use dump_io, only: dump
  implicit none
  character(len=*), intent(in) :: filename
  integer, intent(out) :: ierr
  character(len=256), intent(out) :: errmsg
  !f2py intent(out) ierr, errmsg
  call dump(filename, dumpbytes, ierr, errmsg)
end subroutine sc_write_dump

!> ADOTS (dA/dt from the artificial viscosity, spec §5.0) on the current lists and densities.
subroutine sc_adots(n, da)
  use kinds, only: dp
  use state, only: adot, in_user_order
  use forces, only: adots
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out) :: da(n)
  !f2py intent(out) da
  call adots()
  da = in_user_order(adot, n)
end subroutine sc_adots

!> The AV ingredients on the current lists, densities and velocities (spec §5.1-5.5):
!> div v and abs(curl v) from CALCDIVV, the sound speed c, Balsara's switch f and
!> Hernquist-Katz's q, each from the function the pair loops use (module viscosity).
subroutine sc_viscosity_fields(n, dv, cv, cs, fbal, qhk)
  use kinds, only: dp
  use state, only: divv, curlv, a, rho, hp, in_user_order
  use viscosity, only: calcdivv, balsara_factor, hk_pressure
  use eos, only: sound_speeds
  implicit none
  integer, intent(in) :: n
  real(dp), intent(out) :: dv(n), cv(n), cs(n), fbal(n), qhk(n)
  !f2py intent(out) dv, cv, cs, fbal, qhk
  real(dp), allocatable :: ua(:), urho(:), uh(:)
  call calcdivv()
  dv = in_user_order(divv, n); cv = in_user_order(curlv, n)
  ua = in_user_order(a, n); urho = in_user_order(rho, n); uh = in_user_order(hp, n)
  call sound_speeds(n, ua, urho, cs)
  fbal = balsara_factor(dv, cv, cs, uh)
  qhk = hk_pressure(dv, cs, uh, urho)
end subroutine sc_viscosity_fields

!> Particles off the gravity grid at the last QGRAV (NPOUT, spec §6.6), for progress lines.
subroutine sc_npout(npout)
  use forces, only: npout_grav
  implicit none
  integer, intent(out) :: npout
  !f2py intent(out) npout
  npout = npout_grav
end subroutine sc_npout

!> The OpenMP threads of this process (OMP_NUM_THREADS; 1 where it is unset; module threads).
subroutine sc_threads(nthr)
  use threads, only: threads_init, nthreads
  implicit none
  integer, intent(out) :: nthr
  !f2py intent(out) nthr
  call threads_init()
  nthr = nthreads
end subroutine sc_threads

!> How many NENE calls of this process built the neighbour lists afresh and how many
!> reused them (Verlet skin, module neighbours).
subroutine sc_nene_counts(nbuilt, nreused)
  use neighbours, only: nb => nbuilt, nr => nreused
  implicit none
  integer, intent(out) :: nbuilt, nreused
  !f2py intent(out) nbuilt, nreused
  nbuilt = nb
  nreused = nr
end subroutine sc_nene_counts

!> reuse /= 0: NENE may reuse the Verlet-skin lists (the default); 0: it builds them
!> afresh at every call (for tests that compare the two).
subroutine sc_nene_reuse(reuse)
  use neighbours, only: reuse_lists
  implicit none
  integer, intent(in) :: reuse
  reuse_lists = (reuse /= 0)
end subroutine sc_nene_reuse
!> Wall seconds by phase since the end of the last sc_start (module timing), in the
!> fixed order of starcrash.driver.TIMER_PHASES:
!>   1 NENE, 2 RHOS, 3 VDOTS hydro (and ADOTS), 4 QGRAV, 5 I/O, 6 comm, 7 other,
!>   8 setup (the sc_start itself, not in the total), 9 the per-iteration total (1..7),
!>   10 the wall time since the end of sc_start.
!> tlocal: this rank; tmax, tmean: maximum and mean over the ranks when reduce /= 0
!> (collective: every rank must call it), else this rank's values again. niter: the
!> iterations (sc_step) timed; nranks: the ranks reduced over (1 without reduce).
subroutine sc_timers(reduce, tlocal, tmax, tmean, niter, nranks)
  use kinds, only: dp
  use timing, only: timers_values
  implicit none
  integer, intent(in) :: reduce
  real(dp), intent(out) :: tlocal(10), tmax(10), tmean(10)
  integer, intent(out) :: niter, nranks
  !f2py intent(out) tlocal, tmax, tmean, niter, nranks
  call timers_values(reduce /= 0, tlocal, tmax, tmean, niter, nranks)
end subroutine sc_timers

!> When the core prints the timing table (after each outNNN.sph before the last and at
!> sc_finish): mode = -1 unless QUIET (the default), 0 never, 1 always. The same on every rank.
subroutine sc_timers_config(mode)
  use timing, only: timer_print
  implicit none
  integer, intent(in) :: mode
  timer_print = max(-1, min(1, mode))
end subroutine sc_timers_config

!> Every phase and the iteration count to zero (the clock of the table restarts now).
subroutine sc_timers_reset()
  use timing, only: timers_reset
  implicit none
  call timers_reset()
end subroutine sc_timers_reset

!> Print the timing table now on rank 0, whatever QUIET (collective).
subroutine sc_timers_report()
  use state, only: nit, t
  use timing, only: timers_report
  implicit none
  call timers_report(nit, t)
end subroutine sc_timers_report

!> Move the n loaded particles to new positions, keeping everything else (the neighbour
!> lists included: tests of their reuse).
subroutine sc_set_positions(n, x, y, z)
  use kinds, only: dp
  use state, only: sx => x, sy => y, sz => z, store_in_user_order
  implicit none
  integer, intent(in) :: n
  real(dp), intent(in) :: x(n), y(n), z(n)
  call store_in_user_order(x, sx); call store_in_user_order(y, sy)
  call store_in_user_order(z, sz)
end subroutine sc_set_positions

!> Entries held and allocated by the neighbour lists of this rank: the filtered lists
!> (nbr) and the Verlet-skin supersets (sup), in units of 4-byte indices.
subroutine sc_nene_memory(nbr_used, nbr_cap, sup_used, sup_cap)
  use neighbours, only: list_sizes
  implicit none
  integer, intent(out) :: nbr_used, nbr_cap, sup_used, sup_cap
  !f2py intent(out) nbr_used, nbr_cap, sup_used, sup_cap
  call list_sizes(nbr_used, nbr_cap, sup_used, sup_cap)
end subroutine sc_nene_memory

!> How many owner lists this process searched afresh during reuse (volatile owners of
!> the Verlet-skin scheme, module neighbours).
subroutine sc_nene_volatile(nsearched)
  use neighbours, only: nvolatile
  implicit none
  integer, intent(out) :: nsearched
  !f2py intent(out) nsearched
  nsearched = nvolatile
end subroutine sc_nene_volatile

!> The compiler and the options the core was built with (Fortran 2008
!> compiler_version/compiler_options of this file, which has the flags of every core
!> file): benchmarks print them, since -march (meson option cpu) changes the speed.
subroutine sc_build_info(version, options)
  use, intrinsic :: iso_fortran_env, only: compiler_version, compiler_options
  implicit none
  character(len=512), intent(out) :: version
  character(len=8192), intent(out) :: options   ! -march=native expands to every -m flag
  !f2py intent(out) version, options
  version = compiler_version()
  options = compiler_options()
end subroutine sc_build_info

!> Gas + radiation (module eos, NEOS = 1) at the MUNIT, RUNIT of the last sc_set_input, for
!> checks from Python: for each (rho, T, mu) [code density, K, -] the pressure p and specific
!> energy u [code units], Gamma_1, the entropy s, and the temperatures the inversions find from
!> (rho, u), (rho, p) and (rho, s) [K; -1 where they fail].
subroutine sc_gas_rad(n, rho, tk, mu, p, u, g1, s, t_u, t_p, t_s)
  use kinds, only: dp
  use eos, only: gas_constant, radiation_constant, gas_rad_pressure, gas_rad_energy, gamma1, &
       gas_rad_entropy, temperature_from_u, temperature_from_p, temperature_from_s
  implicit none
  integer, intent(in) :: n
  real(dp), intent(in) :: rho(n), tk(n), mu(n)
  real(dp), intent(out) :: p(n), u(n), g1(n), s(n), t_u(n), t_p(n), t_s(n)
  !f2py intent(out) p, u, g1, s, t_u, t_p, t_s
  real(dp) :: rg, ar
  rg = gas_constant(); ar = radiation_constant()
  p = gas_rad_pressure(rho, tk, mu, rg, ar)
  u = gas_rad_energy(rho, tk, mu, rg, ar)
  g1 = gamma1(rho, tk, mu, rg, ar)
  s = gas_rad_entropy(rho, tk, mu, rg, ar)
  t_u = temperature_from_u(rho, u, mu, rg, ar)
  t_p = temperature_from_p(rho, p, mu, rg, ar)
  t_s = temperature_from_s(rho, s, mu, rg, ar)
end subroutine sc_gas_rad

!> The memory order of the particles (module particle_order): users(i) is the user's number of
!> the particle in slot i (1..n when nothing was reordered). For tests and benchmarks.
subroutine sc_particle_order(n, users)
  use state, only: reordered, user_of
  implicit none
  integer, intent(in) :: n
  integer, intent(out) :: users(n)
  !f2py intent(out) users
  integer :: i
  if (reordered) then
    users = user_of(1:n)
  else
    users = [(i, i = 1, n)]
  end if
end subroutine sc_particle_order
