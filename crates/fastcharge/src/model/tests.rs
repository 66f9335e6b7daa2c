//! Model checks: exact Jacobians against central finite differences (the test oracle).

use super::*;
use crate::integrate::Stepper;

/// A mid-charge state with non-uniform profiles (a few seconds into a 10 A charge).
fn charged_state(grid: GridSpec, mode: ThermalMode) -> (Model, Vec<f64>, Inputs) {
    charged_state_with(CellParameters::vtc5a(), grid, mode)
}

fn charged_state_with(
    params: CellParameters,
    grid: GridSpec,
    mode: ThermalMode,
) -> (Model, Vec<f64>, Inputs) {
    let model = Model::new(params, grid, mode).unwrap();
    let mut st = Stepper::new(model.clone());
    let mut s = st.initial_state(0.3, 288.15).unwrap();
    let u = Inputs {
        current_a: 10.0,
        r_out_k_per_w: 6.0,
        ambient_k: 283.15,
    };
    for _ in 0..8 {
        s = st.step(&s, &u, 1.0).unwrap().0;
    }
    let u = Inputs {
        current_a: 7.5,
        ..u
    };
    (model, s.x, u)
}

fn rhs_of(model: &Model, x: &[f64], u: &Inputs) -> Vec<f64> {
    let pt = model.point(x, u);
    let mut f = vec![0.0; model.n_states()];
    model.rhs(x, u, &Ramp::default(), &pt, &mut f);
    f
}

fn grids() -> Vec<GridSpec> {
    vec![
        GridSpec::tum(),
        GridSpec::converged(),
        GridSpec::finite_volume(12, 4, 3, 5),
    ]
}

#[test]
fn jacobian_matches_finite_differences() {
    for grid in grids() {
        for mode in [ThermalMode::TwoNode, ThermalMode::MeasuredSurface] {
            let (model, x, u) = charged_state(grid, mode);
            check_jacobian(&model, &x, &u, &format!("{:?} {mode:?}", grid.scheme));
        }
    }
}

/// The heat's factor (an estimator's, [`Factor::Heat`]) scales the heat that reaches the core
/// row and nothing else, and keeps the Jacobian, ∂f/∂I included, exact.
#[test]
fn heat_factor_scales_the_core_heat_only() {
    let (mut model, x, u) = charged_state(GridSpec::converged(), ThermalMode::TwoNode);
    let f0 = rhs_of(&model, &x, &u);
    let heat = model.outputs(&x, &model.point(&x, &u)).heat_w;
    assert!(heat > 0.5, "{heat} W");
    model.set_factor(Factor::Heat, 1.3);
    let f1 = rhs_of(&model, &x, &u);
    let ic = model.core_index();
    let c_core = model.params.thermal.core_heat_capacity_j_per_k;
    assert!((f1[ic] - f0[ic] - 0.3 * heat / c_core).abs() < 1e-12);
    for i in (0..f0.len()).filter(|&i| i != ic) {
        assert_eq!(f1[i], f0[i], "row {i}");
    }
    // the heat output stays the model's own
    assert_eq!(model.outputs(&x, &model.point(&x, &u)).heat_w, heat);
    check_jacobian(&model, &x, &u, "heat factor 1.3");
}

/// An entropic change (OCP varying with T, reversible heat) keeps the Jacobian exact, in both
/// voltage forms.
#[test]
fn entropic_change_jacobian_matches_finite_differences() {
    use crate::params::{EntropicChange, StoichFunction, StoichVariable, VoltageForm};
    let mut p = CellParameters::vtc5a();
    // a graphite-like and a cathode-like dU/dT(θ) in V/K (magnitudes of PyBaMM's Moura2016)
    p.negative.entropic_change = Some(EntropicChange {
        dudt_v_per_k: StoichFunction::Polynomial {
            variable: StoichVariable::Stoichiometry,
            coefficients: vec![-4e-4, 5e-4, -1.5e-4],
        },
        reference_temperature_k: 298.15,
    });
    p.positive.entropic_change = Some(EntropicChange {
        dudt_v_per_k: StoichFunction::Polynomial {
            variable: StoichVariable::Stoichiometry,
            coefficients: vec![2e-4, -1e-4],
        },
        reference_temperature_k: 298.15,
    });
    for form in [VoltageForm::Tum, VoltageForm::Pybamm] {
        p.voltage_form = form;
        let (model, x, u) =
            charged_state_with(p.clone(), GridSpec::converged(), ThermalMode::TwoNode);
        check_jacobian(&model, &x, &u, &format!("entropic {form:?}"));
        // the OCP moves with temperature by ∂U/∂T, and the heat gains I T ∂ΔU/∂T
        let pt = model.point(&x, &u);
        let mut xt = x.clone();
        xt[model.core_index()] += 1.0;
        let pt1 = model.point(&xt, &u);
        assert!((model.outputs(&xt, &pt1).ocv_v - model.outputs(&x, &pt).ocv_v).abs() > 1e-5);
        if form == VoltageForm::Pybamm {
            // heat at the surface stoichiometries: irreversible I (U − U_ocv(T)) + reversible
            let y = model.outputs(&x, &pt);
            let e =
                |en: &Option<EntropicChange>, th: f64| en.as_ref().unwrap().dudt_v_per_k.eval(th).0;
            let de = e(
                &model.params.positive.entropic_change,
                y.theta_surface_positive,
            ) - e(
                &model.params.negative.entropic_change,
                y.theta_surface_negative,
            );
            let rev = u.current_a * y.core_temperature_k * de;
            let irr = u.current_a * (y.voltage_v - y.ocv_v);
            assert!(rev.abs() > 1e-3, "reversible heat {rev} W");
            assert!(
                (y.heat_w - irr - rev).abs() < 1e-9,
                "{} vs {irr} + {rev}",
                y.heat_w
            );
        }
    }
}

/// D_e(c, T) and κ(c, T) as temperature tables (not separable) keep the Jacobian exact: the
/// temperature column and the voltage's ∂/∂T come from the tables' T-derivatives.
#[test]
fn temperature_tables_jacobian_matches_finite_differences() {
    use crate::params::TemperatureTables;
    let mut p = CellParameters::vtc5a();
    let temps = vec![263.15, 298.15, 333.15];
    let x: Vec<f64> = (1..=60).map(|i| 60.0 * i as f64).collect();
    for (k, prop) in [
        &mut p.electrolyte.diffusivity,
        &mut p.electrolyte.conductivity,
    ]
    .into_iter()
    .enumerate()
    {
        let base = prop.clone();
        // a c-dependent activation energy: not an Arrhenius factor times a function of c
        let y = temps
            .iter()
            .map(|t| {
                x.iter()
                    .map(|c| {
                        let e = base.activation_energy_j_per_mol * (0.8 + 0.3 * c / 3600.0);
                        let f = base.function.eval(*c).0.max(1e-12);
                        f * crate::params::functions::arrhenius(e, 298.15, *t, 8.314).0
                    })
                    .collect()
            })
            .collect();
        prop.temperature_tables = Some(TemperatureTables {
            temperatures_k: temps.clone(),
            x_mol_per_m3: x.clone(),
            y,
        });
        assert!(prop
            .temperature_tables
            .as_ref()
            .unwrap()
            .check(&k.to_string())
            .is_ok());
    }
    for grid in [GridSpec::converged(), GridSpec::tum()] {
        let (model, x, u) = charged_state_with(p.clone(), grid, ThermalMode::TwoNode);
        check_jacobian(&model, &x, &u, &format!("tables {:?}", grid.scheme));
    }
}

/// Central finite differences of the right-hand side against the structured Jacobian and the
/// input columns, entry by entry.
fn check_jacobian(model: &Model, x: &[f64], u: &Inputs, label: &str) {
    let (model, x, u) = (model, x.to_vec(), *u);
    let n = model.n_states();
    let pt = model.point(&x, &u);
    let mut jac = BandedLowRank::zeros(n, model.jacobian_rank());
    let mut fu = [vec![], vec![]];
    model.jacobian(&x, &u, &pt, &mut jac, &mut fu);
    let dense = jac.to_dense();
    let scale = model.state_scale();
    let f0 = rhs_of(model, &x, &u);
    let fscale: Vec<f64> = (0..n).map(|i| f0[i].abs() + 1e-6 * scale[i]).collect();
    // FD round-off is set by the largest effect in a row (the degree-14 cathode OCP
    // evaluates with ~1e-10 V noise), so entries are compared to 1e-6 of it
    let rowmax: Vec<f64> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| dense[i][j].abs() * scale[j])
                .fold(0.0, f64::max)
        })
        .collect();
    for j in 0..n {
        let h = 1e-5 * scale[j];
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[j] += h;
        xm[j] -= h;
        let fp = rhs_of(model, &xp, &u);
        let fm = rhs_of(model, &xm, &u);
        for i in 0..n {
            let fd = (fp[i] - fm[i]) / (2.0 * h);
            // compare in units of the row's magnitude per the column's scale
            let tol = 1e-5 * (fd.abs() + dense[i][j].abs()) + 1e-6 * rowmax[i] / scale[j];
            let err = (fd - dense[i][j]).abs();
            assert!(
                err <= tol,
                "{label}: J[{i}][{j}] = {:e}, finite difference {fd:e}",
                dense[i][j]
            );
        }
    }
    // input columns
    for (k, h) in [(0usize, 1e-5), (1, 1e-6)] {
        let (up, um) = (u.nudged(k, h), u.nudged(k, -h));
        let fp = rhs_of(model, &x, &up);
        let fm = rhs_of(model, &x, &um);
        for i in 0..n {
            let fd = (fp[i] - fm[i]) / (2.0 * h);
            let tol = 1e-5 * (fd.abs() + fu[k][i].abs()) + 1e-9 * fscale[i];
            assert!(
                (fd - fu[k][i]).abs() <= tol,
                "{label}: dF/du{k}[{i}] = {:e}, finite difference {fd:e}",
                fu[k][i]
            );
        }
    }
}

#[test]
fn output_gradients_match_finite_differences() {
    for grid in grids() {
        let (model, x, u) = charged_state(grid, ThermalMode::TwoNode);
        let pt = model.point(&x, &u);
        let g = model.output_gradients(&x, &pt);
        let scale = model.state_scale();
        let out = |x: &[f64], u: &Inputs| {
            let p = model.point(x, u);
            let y = model.outputs(x, &p);
            (y.voltage_v, y.anode_potential_v)
        };
        for j in 0..model.n_states() {
            // fourth-order central difference: the oracle's truncation error is far below the
            // tolerance even where the OCP curves strongly (last nodes)
            let h = 1e-4 * scale[j];
            let at = |d: f64| {
                let mut xd = x.clone();
                xd[j] += d;
                out(&xd, &u)
            };
            let (v1, p1) = at(h);
            let (v_1, p_1) = at(-h);
            let (v2, p2) = at(2.0 * h);
            let (v_2, p_2) = at(-2.0 * h);
            let fdv = (8.0 * (v1 - v_1) - (v2 - v_2)) / (12.0 * h);
            let fdp = (8.0 * (p1 - p_1) - (p2 - p_2)) / (12.0 * h);
            // floor: the outputs carry ~1e-11 V of round-off (the degree-14 cathode OCP), which
            // a difference over 2h turns into 1e-11/h
            let tol = |a: f64, b: f64| 1e-5 * (a.abs() + b.abs()) + 1e-11 / h;
            assert!(
                (fdv - g.voltage[j]).abs() <= tol(fdv, g.voltage[j]),
                "dU/dx[{j}] {} vs {fdv}",
                g.voltage[j]
            );
            assert!(
                (fdp - g.anode_potential[j]).abs() <= tol(fdp, g.anode_potential[j]),
                "dphi/dx[{j}] {} vs {fdp}",
                g.anode_potential[j]
            );
        }
        let h = 1e-5;
        let (vp, pp) = out(
            &x,
            &Inputs {
                current_a: u.current_a + h,
                ..u
            },
        );
        let (vm, pm) = out(
            &x,
            &Inputs {
                current_a: u.current_a - h,
                ..u
            },
        );
        assert!(((vp - vm) / (2.0 * h) - g.voltage_d_current).abs() < 1e-6);
        assert!(((pp - pm) / (2.0 * h) - g.anode_potential_d_current).abs() < 1e-6);
    }
}

/// The PyBaMM voltage form, solid conductivities and the isothermal mode have exact gradients too.
#[test]
fn pybamm_form_gradients_match_finite_differences() {
    let mut p = CellParameters::vtc5a();
    p.voltage_form = crate::params::VoltageForm::Pybamm;
    p.negative.conductivity_s_per_m = Some(100.0);
    p.positive.conductivity_s_per_m = Some(0.5);
    for mode in [ThermalMode::TwoNode, ThermalMode::Isothermal] {
        let (model, x, u) = charged_state_with(p.clone(), GridSpec::converged(), mode);
        let pt = model.point(&x, &u);
        let g = model.output_gradients(&x, &pt);
        let scale = model.state_scale();
        for j in 0..model.n_states() {
            let h = 1e-4 * scale[j];
            let v = |d: f64| {
                let mut xd = x.clone();
                xd[j] += d;
                let p = model.point(&xd, &u);
                model.outputs(&xd, &p).voltage_v
            };
            let fd = (8.0 * (v(h) - v(-h)) - (v(2.0 * h) - v(-2.0 * h))) / (12.0 * h);
            let tol = 1e-5 * (fd.abs() + g.voltage[j].abs()) + 1e-11 / h;
            assert!(
                (fd - g.voltage[j]).abs() <= tol,
                "{mode:?} dU/dx[{j}] {} vs {fd}",
                g.voltage[j]
            );
        }
        let mut jac = BandedLowRank::zeros(model.n_states(), model.jacobian_rank());
        let mut fu = [vec![], vec![]];
        model.jacobian(&x, &u, &pt, &mut jac, &mut fu);
        let dense = jac.to_dense();
        let ic = model.core_index();
        if mode == ThermalMode::Isothermal {
            assert!(dense[ic].iter().chain(&dense[ic + 1]).all(|v| *v == 0.0));
        } else {
            // the heat row with the surface-OCV heat of the PyBaMM form
            let rowmax = (0..model.n_states())
                .map(|j| dense[ic][j].abs() * scale[j])
                .fold(0.0, f64::max);
            for j in 0..model.n_states() {
                let h = 1e-5 * scale[j];
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[j] += h;
                xm[j] -= h;
                let fd = (rhs_of(&model, &xp, &u)[ic] - rhs_of(&model, &xm, &u)[ic]) / (2.0 * h);
                let tol = 1e-5 * (fd.abs() + dense[ic][j].abs()) + 1e-6 * rowmax / scale[j];
                assert!(
                    (fd - dense[ic][j]).abs() <= tol,
                    "heat row [{j}]: {} vs {fd}",
                    dense[ic][j]
                );
            }
        }
    }
}

/// A set with side reactions as asked, and a charged state in which every side term is
/// nonzero: plated and dead lithium present, the SEI grown beyond its initial thickness.
fn side_state(
    sei: Option<crate::params::SeiModel>,
    plating: Option<crate::params::PlatingModel>,
    potential: crate::params::SidePotential,
    grid: GridSpec,
    form: crate::params::VoltageForm,
) -> (Model, Vec<f64>, Inputs) {
    let mut p = CellParameters::vtc5a();
    p.voltage_form = form;
    p.negative.conductivity_s_per_m = Some(100.0);
    let sr = &mut p.side_reactions;
    sr.enabled = crate::params::SideReactionSet {
        sei: sei.is_some(),
        plating: plating.is_some(),
    };
    sr.potential = potential;
    if let Some(m) = sei {
        sr.sei.model = m;
    }
    if let Some(m) = plating {
        sr.plating.model = m;
        // an Arrhenius plating rate, so its T-slope is tested too
        sr.plating.activation_energy_j_per_mol = 20e3;
    }
    let (model, mut x, u) = charged_state_with(p, grid, ThermalMode::TwoNode);
    let l = model.layout().clone();
    if let Some(k) = l.sei {
        x[k] *= 1.2;
    }
    if let Some(k) = l.plating {
        x[k] = 50.0;
        x[k + 1] = 5.0;
    }
    (model, x, u)
}

#[test]
fn side_reaction_jacobians_match_finite_differences() {
    use crate::params::{PlatingModel as P, SeiModel as S, SidePotential as Z, VoltageForm as F};
    let seis = [
        S::SolventDiffusionLimited,
        S::ReactionLimited,
        S::EcReactionLimited,
    ];
    let platings = [P::PartiallyReversible, P::Reversible, P::Irreversible];
    let mut k = 0;
    for grid in grids() {
        for potential in [Z::XAverage, Z::Distributed, Z::Separator] {
            for form in [F::Tum, F::Pybamm] {
                let (sei, plating) = (seis[k % 3], platings[(k / 3) % 3]);
                k += 1;
                for (s, p) in [
                    (Some(sei), Some(plating)),
                    (Some(sei), None),
                    (None, Some(plating)),
                ] {
                    let (model, x, u) = side_state(s, p, potential, grid, form);
                    let label = format!("{:?} {potential:?} {form:?} {s:?} {p:?}", grid.scheme);
                    let pt = model.point(&x, &u);
                    if p.is_some() {
                        assert!(pt.side.plating_a_per_m2 != 0.0, "{label}");
                    }
                    if s.is_some() {
                        assert!(pt.side.sei_a_per_m2 < 0.0, "{label}");
                    }
                    check_jacobian(&model, &x, &u, &label);
                }
            }
        }
    }
}

/// φ⁻ at the separator: below the x-average on charge, equal at rest with a uniform
/// electrolyte, and its gradient exact (it is offered to the controllers as a constraint).
#[test]
fn separator_potential_and_its_gradient() {
    use crate::params::{SidePotential as Z, VoltageForm as F};
    for grid in grids() {
        for form in [F::Tum, F::Pybamm] {
            let (model, x, u) = side_state(None, None, Z::Distributed, grid, form);
            let pt = model.point(&x, &u);
            let y = model.outputs(&x, &pt);
            assert!(
                y.anode_potential_separator_v < y.anode_potential_v - 1e-3,
                "{form:?}: {} vs {}",
                y.anode_potential_separator_v,
                y.anode_potential_v
            );
            let x0 = model.initial_state(0.5, 298.15).unwrap();
            let rest = Inputs {
                current_a: 0.0,
                ..u
            };
            let p0 = model.point(&x0, &rest);
            let y0 = model.outputs(&x0, &p0);
            assert!((y0.anode_potential_separator_v - y0.anode_potential_v).abs() < 1e-12);
            let (gsep, gsep_i) = model.separator_potential_gradient(&x, &pt);
            let scale = model.state_scale();
            let sep = |x: &[f64], u: &Inputs| {
                let p = model.point(x, u);
                model.outputs(x, &p).anode_potential_separator_v
            };
            for j in 0..model.n_states() {
                let h = 1e-4 * scale[j];
                let at = |d: f64| {
                    let mut xd = x.clone();
                    xd[j] += d;
                    sep(&xd, &u)
                };
                let fd = (8.0 * (at(h) - at(-h)) - (at(2.0 * h) - at(-2.0 * h))) / (12.0 * h);
                let gj = gsep[j];
                assert!(
                    (fd - gj).abs() <= 1e-5 * (fd.abs() + gj.abs()) + 1e-11 / h,
                    "{form:?} dphi_sep/dx[{j}] {gj} vs {fd}"
                );
            }
            let h = 1e-5;
            let fd = (sep(&x, &u.nudged(0, h)) - sep(&x, &u.nudged(0, -h))) / (2.0 * h);
            assert!((fd - gsep_i).abs() < 1e-6);
        }
    }
}

/// Cyclable lithium (both particles, exact finite-volume inventory) plus the lithium lost to
/// SEI and plating stays constant through a cold fast charge that plates.
#[test]
fn lithium_is_conserved_with_side_reactions() {
    use crate::params::SideReactionSet;
    let mut p = CellParameters::vtc5a();
    p.side_reactions.enabled = SideReactionSet::ALL;
    let model = Model::new(
        p,
        GridSpec::finite_volume(12, 4, 3, 5),
        ThermalMode::TwoNode,
    )
    .unwrap();
    let mut st = Stepper::new(model.clone());
    let mut s = st.initial_state(0.2, 273.15).unwrap();
    let u = Inputs {
        current_a: 12.0,
        r_out_k_per_w: 6.0,
        ambient_k: 273.15,
    };
    let total = |x: &[f64]| {
        let y = model.outputs(x, &model.point(x, &u));
        let f = model.params.constants.faraday_c_per_mol;
        model.solid_lithium_mol(x, &u) + (y.sei_loss_ah + y.plating_loss_ah) * 3600.0 / f
    };
    let n0 = total(&s.x);
    let mut lost = 0.0;
    for _ in 0..400 {
        s = st.step(&s, &u, 1.0).unwrap().0;
        let y = st.outputs(&s.x, &u);
        lost = y.sei_loss_ah + y.plating_loss_ah;
    }
    assert!(lost > 1e-4, "the cold charge should plate: lost {lost} Ah");
    let n1 = total(&s.x);
    assert!(
        ((n1 - n0) / n0).abs() < 1e-10,
        "lithium {n0} → {n1} mol (lost {lost} Ah)"
    );
}

/// The ageing of skipped cycles moves lithium from the negative particle into SEI and dead
/// lithium without creating or destroying any, and refuses to take more than the particle has.
#[test]
fn skipped_ageing_conserves_lithium() {
    use crate::params::SideReactionSet;
    for grid in grids() {
        let mut p = CellParameters::vtc5a();
        p.side_reactions.enabled = SideReactionSet::ALL;
        let model = Model::new(p, grid, ThermalMode::TwoNode).unwrap();
        let mut x = model.initial_state(0.3, 298.15).unwrap();
        let u = Inputs {
            current_a: 0.0,
            r_out_k_per_w: 14.0,
            ambient_k: 298.15,
        };
        let f = model.params.constants.faraday_c_per_mol;
        let total = |x: &[f64]| {
            let y = model.outputs(x, &model.point(x, &u));
            model.solid_lithium_mol(x, &u) + (y.sei_loss_ah + y.plating_loss_ah) * 3600.0 / f
        };
        let n0 = total(&x);
        let soc0 = model.outputs(&x, &model.point(&x, &u)).soc;
        model.add_ageing(&mut x, 2e-9, 30.0).unwrap();
        let y = model.outputs(&x, &model.point(&x, &u));
        assert!(y.sei_loss_ah > 1e-4 && y.plating_loss_ah > 1e-4);
        assert!(
            y.soc < soc0,
            "the lost lithium comes from the negative particle"
        );
        assert!(
            ((total(&x) - n0) / n0).abs() < 1e-12,
            "{:?}: {n0} → {}",
            grid.scheme,
            total(&x)
        );
        let e = model.add_ageing(&mut x, 1e-3, 0.0).unwrap_err();
        assert!(e.to_string().contains("no cyclable lithium left"), "{e}");
    }
}

/// The added entropic knots: with no departures they are the line (inside the window and
/// past it), with departures they pass through the knots' values at 0, 25, 50 and 100 %
/// SOC, and the model's OCV temperature slope follows them.
#[test]
fn added_entropic_knots_pass_through_their_values() {
    let p = CellParameters::vtc5a();
    let e = &p.positive;
    let soc_theta = |s: f64| e.stoichiometry_at_soc(s);
    let at = |k: &[(f64, f64)], th: f64| {
        let i = k.windows(2).position(|w| th < w[1].0).unwrap();
        let ((xa, ya), (xb, yb)) = (k[i], k[i + 1]);
        ya + (th - xa) * (yb - ya) / (xb - xa)
    };
    let line = added_entropic_knots(e, [-2e-4, 3e-4, 0.0, 0.0]);
    let (slope, zero) = added_entropic_line(e, [-2e-4, 3e-4]);
    for k in 0..=20 {
        let th = k as f64 / 20.0;
        assert!((at(&line, th) - (zero + slope * th)).abs() < 1e-15, "{th}");
    }
    let v = [-2e-4, 3e-4, 4e-4, 1e-4];
    let knots = added_entropic_knots(e, v);
    assert!(knots.windows(2).all(|w| w[0].0 < w[1].0));
    let want = [
        (0.0, -2e-4),
        (0.25, -0.75e-4 + 4e-4),
        (0.5, 0.5e-4 + 1e-4),
        (1.0, 3e-4),
    ];
    for (s, w) in want {
        assert!(
            (at(&knots, soc_theta(s)) - w).abs() < 1e-15,
            "{s}: {}",
            at(&knots, soc_theta(s))
        );
    }
    // the model's: ∂U_OCV/∂T at rest at 25 % SOC is the knot's
    let mut m = Model::new(p.clone(), GridSpec::converged(), ThermalMode::TwoNode).unwrap();
    let per_ln = ENTROPIC_V_PER_K_PER_LN;
    for (f, x) in [
        (Factor::PositiveEntropicLow, v[0]),
        (Factor::PositiveEntropicHigh, v[1]),
        (Factor::PositiveEntropic25, v[2]),
        (Factor::PositiveEntropic50, v[3]),
    ] {
        m.set_factor(f, (x / per_ln).exp());
    }
    let ocv_at = |m: &Model, t: f64| {
        let x = m.initial_state(0.25, t).unwrap();
        let u = Inputs {
            current_a: 0.0,
            r_out_k_per_w: 14.0,
            ambient_k: t,
        };
        m.outputs(&x, &m.point(&x, &u)).ocv_v
    };
    let base = Model::new(p, GridSpec::converged(), ThermalMode::TwoNode).unwrap();
    let dudt = |m: &Model| (ocv_at(m, 300.0) - ocv_at(m, 290.0)) / 10.0;
    let added = dudt(&m) - dudt(&base);
    assert!((added - (-0.75e-4 + 4e-4)).abs() < 2e-6, "{added}");
}

/// The OCV's hysteresis lifts the charge voltage by H(T) tanh(I/I_h) and lowers a discharge's
/// by as much, heats the cell by I H, leaves φ⁻ and the OCV alone, and keeps the Jacobian and
/// the output gradients exact (I_h of 5 A, so that the branch's current slope is tested too).
#[test]
fn hysteresis_lifts_the_charge_heats_and_keeps_the_jacobian_exact() {
    use crate::params::Hysteresis;
    let h = Hysteresis {
        charge_v: 0.012,
        slope_v_per_k: -2e-4,
        reference_temperature_k: 293.15,
        current_scale_a: 5.0,
    };
    let with = CellParameters {
        hysteresis: Some(h),
        ..CellParameters::vtc5a()
    };
    for mode in [ThermalMode::TwoNode, ThermalMode::MeasuredSurface] {
        let (model, x, u) = charged_state_with(with.clone(), GridSpec::converged(), mode);
        let plain = Model::new(CellParameters::vtc5a(), GridSpec::converged(), mode).unwrap();
        check_jacobian(&model, &x, &u, &format!("hysteresis {mode:?}"));
        for current in [u.current_a, -u.current_a, 0.0] {
            let u = Inputs {
                current_a: current,
                ..u
            };
            let (a, b) = (
                model.outputs(&x, &model.point(&x, &u)),
                plain.outputs(&x, &plain.point(&x, &u)),
            );
            let lift = h.at(a.core_temperature_k).0 * (current / 5.0).tanh();
            assert!(
                (a.voltage_v - b.voltage_v - lift).abs() < 1e-12,
                "{current} A"
            );
            assert!(
                (a.heat_w - b.heat_w - current * lift).abs() < 1e-12,
                "{current} A"
            );
            assert_eq!(a.anode_potential_v, b.anode_potential_v);
            assert_eq!(a.ocv_v, b.ocv_v);
        }
        // the voltage's current and core-temperature slopes
        let g = model.output_gradients(&x, &model.point(&x, &u));
        let v_at = |x: &[f64], i: f64| {
            let u = Inputs { current_a: i, ..u };
            model.outputs(x, &model.point(x, &u)).voltage_v
        };
        let d = 1e-5;
        let fd_i = (v_at(&x, u.current_a + d) - v_at(&x, u.current_a - d)) / (2.0 * d);
        assert!(
            (fd_i - g.voltage_d_current).abs() < 1e-6,
            "{fd_i} vs {}",
            g.voltage_d_current
        );
        let ic = model.core_index();
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[ic] += 1e-3;
        xm[ic] -= 1e-3;
        let fd_t = (v_at(&xp, u.current_a) - v_at(&xm, u.current_a)) / 2e-3;
        assert!(
            (fd_t - g.voltage[ic]).abs() < 1e-8,
            "{fd_t} vs {}",
            g.voltage[ic]
        );
        // where the line is below zero the gap is closed: H = 0, the set's own outputs
        let closed = Hysteresis {
            charge_v: 0.0,
            slope_v_per_k: 2e-4,
            ..h
        };
        let t = model.outputs(&x, &model.point(&x, &u)).core_temperature_k;
        assert!(
            closed.charge_v + closed.slope_v_per_k * (t - 293.15) < 0.0,
            "{t} K"
        );
        let c = Model::new(
            CellParameters {
                hysteresis: Some(closed),
                ..CellParameters::vtc5a()
            },
            GridSpec::converged(),
            mode,
        )
        .unwrap();
        let (a, b) = (
            c.outputs(&x, &c.point(&x, &u)),
            plain.outputs(&x, &plain.point(&x, &u)),
        );
        assert_eq!((a.voltage_v, a.heat_w), (b.voltage_v, b.heat_w));
        check_jacobian(&c, &x, &u, &format!("closed hysteresis {mode:?}"));
    }
}
