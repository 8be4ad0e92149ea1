//! Every validation rule of spec section 8 returns the right error variant, naming the argument.

mod common;

use common::Owned;
use riskcore::{RiskConfig, RiskError, score};

fn err(o: &Owned) -> RiskError {
    score(&o.scene(), &RiskConfig::default(), Some(1)).expect_err("must be rejected")
}

#[test]
fn a_valid_scene_is_accepted() {
    let o = Owned::simple(2, 5, 2, 1);
    let dims = o.scene().validate().unwrap();
    assert_eq!(
        (dims.n_candidates, dims.n_steps, dims.n_agents, dims.n_modes),
        (2, 5, 2, 1)
    );
}

#[test]
fn shapes() {
    let mut o = Owned::simple(2, 5, 2, 1);
    o.ego = ndarray::Array3::zeros((2, 5, 5));
    assert!(matches!(
        err(&o),
        RiskError::Shape {
            arg: "ego_states",
            ..
        }
    ));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.means = ndarray::Array4::zeros((2, 1, 4, 2));
    assert!(matches!(
        err(&o),
        RiskError::Shape {
            arg: "agent_means",
            ..
        }
    ));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.covs = ndarray::Array5::zeros((2, 1, 5, 2, 3));
    assert!(matches!(
        err(&o),
        RiskError::Shape {
            arg: "agent_covs",
            ..
        }
    ));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.sizes = ndarray::Array2::ones((3, 2));
    assert!(matches!(
        err(&o),
        RiskError::Shape {
            arg: "agent_sizes",
            ..
        }
    ));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.types.pop();
    assert!(matches!(
        err(&o),
        RiskError::Shape {
            arg: "agent_types",
            ..
        }
    ));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.probs = Some(ndarray::Array2::ones((2, 2)));
    assert!(matches!(
        err(&o),
        RiskError::Shape {
            arg: "mode_probs",
            ..
        }
    ));
}

#[test]
fn empty_inputs() {
    let mut o = Owned::simple(2, 5, 2, 1);
    o.ego = ndarray::Array3::zeros((0, 5, 4));
    assert!(matches!(
        err(&o),
        RiskError::Empty {
            arg: "ego_states",
            ..
        }
    ));
    let o = Owned::simple(2, 0, 2, 1);
    assert!(matches!(
        err(&o),
        RiskError::Empty {
            arg: "ego_states",
            ..
        }
    ));
    let o = Owned::simple(2, 5, 2, 0);
    assert!(matches!(
        err(&o),
        RiskError::Empty {
            arg: "agent_means",
            ..
        }
    ));
    // N = 0 is allowed.
    let o = Owned::simple(2, 5, 0, 1);
    let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    assert_eq!(out.n_agents, 0);
}

#[test]
fn non_finite_reports_the_first_index() {
    let mut o = Owned::simple(2, 5, 2, 1);
    o.means[[1, 0, 3, 1]] = f64::NAN;
    o.means[[1, 0, 4, 0]] = f64::INFINITY;
    assert_eq!(
        err(&o),
        RiskError::NonFinite {
            arg: "agent_means",
            index: vec![1, 0, 3, 1]
        }
    );
    let mut o = Owned::simple(2, 5, 2, 1);
    o.ego[[1, 2, 3]] = f64::NEG_INFINITY;
    assert_eq!(
        err(&o),
        RiskError::NonFinite {
            arg: "ego_states",
            index: vec![1, 2, 3]
        }
    );
}

#[test]
fn non_psd_covariance() {
    let mut o = Owned::simple(2, 5, 2, 1);
    o.covs[[1, 0, 2, 0, 1]] = 5.0; // asymmetric
    assert!(
        matches!(err(&o), RiskError::NotPsd { arg: "agent_covs", ref index, .. } if *index == vec![1, 0, 2])
    );
    let mut o = Owned::simple(2, 5, 2, 1);
    o.covs[[0, 0, 1, 0, 1]] = 2.0;
    o.covs[[0, 0, 1, 1, 0]] = 2.0; // det = 0.25 - 4 < 0
    assert!(matches!(err(&o), RiskError::NotPsd { ref index, .. } if *index == vec![0, 0, 1]));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.covs[[0, 0, 0, 0, 0]] = -0.5;
    assert!(matches!(err(&o), RiskError::NotPsd { .. }));
    // Exactly zero is allowed (fallback), and a singular PSD matrix too.
    let mut o = Owned::simple(2, 5, 2, 1);
    o.covs.slice_mut(ndarray::s![0, 0, 0, .., ..]).fill(0.0);
    o.covs[[1, 0, 0, 1, 1]] = 0.0;
    assert!(score(&o.scene(), &RiskConfig::default(), Some(1)).is_ok());
}

/// Session 38: the PSD test is scale-free in its evaluation too. a d, b² and the tolerance's s² were
/// formed from the entries as given, so an indefinite matrix of 1e200 m² passed (a d overflowed to a
/// NaN determinant), one of 1e-200 passed (a d underflowed to 0), and [[0, 1e-200], [1e-200, 0]]
/// was refused as "negative determinant 0".
#[test]
fn session_38_covariance_check_is_scale_free() {
    use riskcore::input::check_covariance;
    for scale in [1e-300, 1e-200, 1e-120, 1e-3, 1.0, 1e6, 1e120, 1e200, 1e300] {
        // PSD (one singular) at every scale
        assert_eq!(
            check_covariance([[scale, 0.5 * scale], [0.5 * scale, scale]]),
            Ok(()),
            "{scale}"
        );
        assert_eq!(
            check_covariance([[scale, scale], [scale, scale]]),
            Ok(()),
            "{scale}"
        );
        assert_eq!(
            check_covariance([[scale, 0.0], [0.0, 0.0]]),
            Ok(()),
            "{scale}"
        );
        // indefinite at every scale: det/s² = -0.0201, -1, -1
        for m in [
            [[scale, 1.01 * scale], [1.01 * scale, scale]],
            [[scale, scale], [scale, 0.0]],
            [[0.0, scale], [scale, 0.0]],
        ] {
            let detail = check_covariance(m).expect_err(&format!("{m:?} passed"));
            assert!(detail.starts_with("negative eigenvalue -"), "{detail}");
            assert!(!detail.contains(" 0 ") && detail.len() < 100, "{detail}");
        }
        // asymmetric and negative-variance details print tiny entries in exponent form
        let asym = check_covariance([[scale, 0.5 * scale], [0.2 * scale, scale]]).unwrap_err();
        assert!(
            asym.starts_with("not symmetric") && asym.len() < 100,
            "{asym}"
        );
        let neg = check_covariance([[-scale, 0.0], [0.0, scale]]).unwrap_err();
        assert!(
            neg.starts_with("negative variance") && neg.len() < 100,
            "{neg}"
        );
    }
    let detail = check_covariance([[0.0, 1e-200], [1e-200, 0.0]]).unwrap_err();
    assert_eq!(detail, "negative eigenvalue -1e-200");
    // in the scene: the 1e200 m² indefinite matrix is refused where it was accepted
    let mut o = Owned::simple(2, 5, 2, 1);
    for (i, k, v) in [
        (0, 0, 1e200),
        (0, 1, 1.01e200),
        (1, 0, 1.01e200),
        (1, 1, 1e200),
    ] {
        o.covs[[1, 0, 3, i, k]] = v;
    }
    assert!(
        matches!(err(&o), RiskError::NotPsd { arg: "agent_covs", ref index, .. } if *index == vec![1, 0, 3])
    );
}

#[test]
fn ranges() {
    let mut o = Owned::simple(2, 5, 2, 1);
    o.sizes[[1, 1]] = -1.0;
    assert!(
        matches!(err(&o), RiskError::OutOfRange { arg: "agent_sizes", ref index, .. } if *index == vec![1, 1])
    );
    let mut o = Owned::simple(2, 5, 2, 1);
    o.sizes[[0, 0]] = 0.0;
    assert!(matches!(
        err(&o),
        RiskError::OutOfRange {
            arg: "agent_sizes",
            ..
        }
    ));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.dt = 0.0;
    assert!(matches!(err(&o), RiskError::OutOfRange { arg: "dt", .. }));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.dt = f64::NAN;
    assert!(matches!(err(&o), RiskError::NonFinite { arg: "dt", .. }));
    // Regression (session 31): a scalar's message read "dt[]: value is NaN ...".
    assert_eq!(
        err(&o).to_string(),
        "dt: value is NaN or infinite (all values must be finite)"
    );
    let mut o = Owned::simple(2, 5, 2, 1);
    o.ego_params.length = -4.0;
    assert!(matches!(
        err(&o),
        RiskError::OutOfRange {
            arg: "ego_length",
            ..
        }
    ));
    let mut o = Owned::simple(2, 5, 2, 1);
    o.masses = Some(ndarray::arr1(&[1000.0, 0.0]));
    assert!(
        matches!(err(&o), RiskError::OutOfRange { arg: "agent_masses", ref index, .. } if *index == vec![1])
    );
}

/// Regression (session 39): a dt whose square underflows to 0 (1e-200 s) passed `dt > 0`, and with
/// a jerk weight every candidate of constant speed cost 0 / 0 = NaN; it is now refused, naming dt
/// and the rule, and the smallest accepted dt gives finite costs.
#[test]
fn session_39_a_dt_whose_square_underflows_is_refused() {
    let cfg = RiskConfig {
        w_jerk: 1.0,
        ..RiskConfig::default()
    };
    for dt in [1e-200, 5e-324, 1e-160, riskcore::input::MIN_DT * 0.999] {
        let mut o = Owned::simple(2, 5, 1, 1);
        o.dt = dt;
        let e = score(&o.scene(), &cfg, Some(1)).expect_err("must be rejected");
        assert!(
            matches!(e, RiskError::OutOfRange { arg: "dt", .. }),
            "{dt}: {e}"
        );
        assert!(e.to_string().contains("dt² is a normal number"), "{e}");
    }
    let mut o = Owned::simple(2, 5, 1, 1);
    o.dt = riskcore::input::MIN_DT;
    let out = score(&o.scene(), &cfg, Some(1)).unwrap();
    assert!(out.cost.iter().all(|c| !c.is_nan()), "{:?}", out.cost);
}

/// Regression (session 39): agent sizes of 1e200 m gave the type rule an infinite mass and delta-v
/// inf / inf = NaN, which rated the ego's harm 1; an ego and an agent of 1e308 kg added up to an
/// infinite total and both delta-v 0. Both are refused, naming the argument, the index and the rule;
/// the largest accepted values still give finite harms.
#[test]
fn session_39_masses_that_overflow_are_refused() {
    let mut o = Owned::simple(1, 5, 2, 1);
    o.sizes[[1, 0]] = 1e200;
    o.sizes[[1, 1]] = 1e200;
    let e = err(&o);
    assert!(
        matches!(e, RiskError::OutOfRange { arg: "agent_sizes", ref index, .. } if *index == vec![1]),
        "{e}"
    );
    assert!(e.to_string().contains("finite area"), "{e}");
    // A pedestrian's mass does not come from its size: accepted.
    o.types[1] = riskcore::AgentType::Pedestrian;
    assert!(score(&o.scene(), &RiskConfig::default(), Some(1)).is_ok());
    let mut o = Owned::simple(1, 5, 1, 1);
    o.ego_params.length = 1e200;
    o.ego_params.width = 1e200;
    assert!(matches!(
        err(&o),
        RiskError::OutOfRange {
            arg: "ego_length",
            ..
        }
    ));
    let mut o = Owned::simple(1, 5, 2, 1);
    o.masses = Some(ndarray::arr1(&[1500.0, 1e308]));
    let e = err(&o);
    assert!(
        matches!(e, RiskError::OutOfRange { arg: "agent_masses", ref index, .. } if *index == vec![1]),
        "{e}"
    );
    let mut o = Owned::simple(1, 5, 1, 1);
    o.ego_params.mass = Some(f64::MAX);
    assert!(matches!(
        err(&o),
        RiskError::OutOfRange {
            arg: "ego_mass",
            ..
        }
    ));
    let mut o = Owned::simple(1, 5, 1, 1);
    o.ego_params.mass = Some(riskcore::input::MAX_MASS_KG);
    o.masses = Some(ndarray::arr1(&[riskcore::input::MAX_MASS_KG]));
    let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    assert!(
        out.max_harm
            .iter()
            .chain(&out.ego_risk)
            .all(|h| h.is_finite())
    );
}

#[test]
fn mode_probabilities() {
    let mut o = Owned::simple(2, 5, 2, 2);
    o.probs = Some(ndarray::arr2(&[[0.5, 0.5], [0.7, 0.2]]));
    assert!(
        matches!(err(&o), RiskError::OutOfRange { arg: "mode_probs", ref index, .. } if *index == vec![1])
    );
    o.probs = Some(ndarray::arr2(&[[1.2, -0.2], [0.5, 0.5]]));
    assert!(
        matches!(err(&o), RiskError::OutOfRange { arg: "mode_probs", ref index, .. } if *index == vec![0, 0])
    );
    o.probs = Some(ndarray::arr2(&[[0.5, 0.5 + 5e-7], [0.5, 0.5]]));
    assert!(score(&o.scene(), &RiskConfig::default(), Some(1)).is_ok());
}

#[test]
fn polylines() {
    let mut o = Owned::simple(2, 5, 2, 1);
    o.boundary = vec![
        ndarray::arr2(&[[0.0, 5.0], [10.0, 5.0]]),
        ndarray::arr2(&[[0.0, 5.0]]),
    ];
    assert!(
        matches!(err(&o), RiskError::OutOfRange { arg: "road_boundary", ref index, .. } if *index == vec![1])
    );
    o.boundary = vec![ndarray::arr2(&[[0.0, 5.0], [f64::NAN, 5.0]])];
    assert_eq!(
        err(&o),
        RiskError::NonFinite {
            arg: "road_boundary",
            index: vec![0, 1, 0]
        }
    );
}

#[test]
fn config_rules() {
    let o = Owned::simple(2, 5, 2, 1);
    let bad = RiskConfig {
        gate_probability: 0.0,
        ..RiskConfig::default()
    };
    assert!(matches!(
        score(&o.scene(), &bad, Some(1)),
        Err(RiskError::Config {
            field: "gate_probability",
            ..
        })
    ));
    let bad = RiskConfig {
        w_lateral: 1.0,
        ..RiskConfig::default()
    };
    assert!(matches!(
        score(&o.scene(), &bad, Some(1)),
        Err(RiskError::Config {
            field: "w_lateral",
            ..
        })
    ));
    assert!(matches!(
        score(&o.scene(), &RiskConfig::default(), Some(0)),
        Err(RiskError::OutOfRange {
            arg: "num_threads",
            ..
        })
    ));
}

#[test]
fn inputs_are_not_modified() {
    let o = Owned::simple(3, 6, 2, 2);
    let before = o.clone();
    score(&o.scene(), &RiskConfig::default(), Some(2)).unwrap();
    assert_eq!(o.means, before.means);
    assert_eq!(o.covs, before.covs);
    assert_eq!(o.ego, before.ego);
}
