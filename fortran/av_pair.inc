! av_pair.inc: Pi_ij of the artificial viscosities (NAV = 1-4, module forces' header) for an
! approaching pair (w_ij < 0), and umax, the largest AV signal speed of the owner's pairs. A code
! fragment INCLUDEd into the two pair loops of module forces (owner_pairs, StarCrash 1.0's, and
! owner_gradh_pairs, NGRADH = 1), so that both run the same lines inline (a call per pair would
! cost the loops their registers). It reads the loops' locals: i, j, wij, r2, hi, and the
! arrays ph, pcs, pfac, pp, prho (sound speed, the scheme's factor, POR2, rho); it sets hij, mu,
! ci2, aij and pij.
hij = 0.5_dp * (hi + ph(j))
select case (nav)
case (1)
  if (pcs(i) + pcs(j) > 0) then
    mu = hij * wij * (pfac(i) + pfac(j)) / ((pcs(i) + pcs(j)) * (r2 + eta2 * hij * hij))
    pij = 0.5_dp * gam * (pp(i) + pp(j)) * (-alpha * mu + beta * mu * mu)
    umax = max(umax, 0.5_dp * (pcs(i) + pcs(j)) * abs(mu))
  end if
case (2)
  mu = wij / (hij * (r2 / (hij * hij) + eta2))
  ci2 = 0.5_dp * (pcs(i)**2 + pcs(j)**2)
  pij = (-alpha * mu * sqrt(ci2) + beta * mu * mu) / (0.5_dp * (prho(i) + prho(j)))
  umax = max(umax, abs(mu))
case (3)
  pij = pfac(i) + pfac(j)
case (4)
  ! Monaghan's Pi with alpha_ij = (alpha_i + alpha_j)/2, beta scaled with it
  mu = wij / (hij * (r2 / (hij * hij) + eta2))
  ci2 = 0.5_dp * (pcs(i)**2 + pcs(j)**2)
  aij = 0.5_dp * (pfac(i) + pfac(j))
  pij = aij * (-mu * sqrt(ci2) + beta_per_alpha * mu * mu) / (0.5_dp * (prho(i) + prho(j)))
  umax = max(umax, abs(mu))
end select
