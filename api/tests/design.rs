//! Design searches as the api reads and runs them: bad bodies refused by the field at fault, cases
//! and Monte Carlo samples expanded deterministically, and small real searches on the engine that
//! improve on their start, the same seed giving the same report bit for bit.

#![allow(clippy::unwrap_used)] // Tests: a failed unwrap is a failed test.

use seasim_api::Limits;
use seasim_api::design::{
    CaseOutcome, Design, DesignReport, DesignSearch, MAX_DESIGN_EVALUATIONS, WALL_TIME_STOP,
    engine, parse_design, run_design,
};
use serde::Deserialize;
use serde_json::{Value, json};
use sim_engine::{Memo, Scenario};

fn design(body: &Value) -> Result<Design, seasim_api::FieldError> {
    parse_design(&body.to_string())?.design(&Limits::default())
}

/// A short scenario whose window after the transient is not empty, with the digital gain set: a
/// run takes milliseconds over the whole range the searches explore.
fn short_base() -> Value {
    json!({"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "gains": {"set": "digital"}})
}

/// `body` with the top-level fields of `extra` set on it (a field it does not have is added last).
fn with_fields(mut body: Value, extra: Value) -> Value {
    for (k, v) in extra.as_object().unwrap() {
        body[k] = v.clone();
    }
    body
}

fn minimal(extra: Value) -> Value {
    with_fields(
        json!({
            "base": short_base(),
            "parameters": [{"path": "gains.c", "range": [1, 100], "log": true}],
            "budget": {"evaluations": 10}
        }),
        extra,
    )
}

/// The bad bodies, each case the top-level fields it sets on the `minimal` body (`set`), the field
/// at fault (`path`) and words the reason contains (`reason`). A case may carry a `note` on what
/// it shows, which no check reads.
const BAD_BODIES: &str = include_str!("design_cases.json");

/// A case of [`BAD_BODIES`].
#[derive(Deserialize)]
struct BadBody {
    set: Value,
    path: String,
    reason: Vec<String>,
}

#[test]
fn bad_bodies_are_refused_naming_the_field() {
    let table: Vec<BadBody> =
        serde_json::from_str(BAD_BODIES).unwrap_or_else(|e| panic!("design_cases.json: {e}"));
    assert_eq!(table.len(), 40, "the cases of design_cases.json");
    // The case of a budget one over the limit asks for 10001 evaluations.
    assert_eq!(MAX_DESIGN_EVALUATIONS, 10_000);
    for case in table {
        let body = minimal(case.set);
        let e = design(&body).expect_err(&format!("refused: {body}"));
        assert_eq!(e.field, case.path, "{body}: {e}");
        for w in &case.reason {
            assert!(e.reason.contains(w), "{body}: {e} should contain {w:?}");
        }
    }
}

#[test]
fn defaults_come_from_the_base_as_it_compiles() {
    let d = design(&json!({
        "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "gains": {"set": "digital", "k1": 40},
                 "controller": {"kind": "smc"}},
        "parameters": [
            {"path": "gains.c", "range": [1, 1000]},
            {"path": "gains.k1", "range": [1, 100]},
            {"path": "gains.lambda", "range": [1e-9, 1], "log": true},
            {"path": "plant.B", "range": [0.1, 10]}
        ],
        "budget": {"evaluations": 5}
    }))
    .unwrap();
    // The digital set's c and lambda, the base's own k1, Table I's B.
    assert_eq!(d.start(), vec![100.0, 40.0, 3e-7, 0.5]);
    let pid = design(&json!({
        "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "controller": {"kind": "pid"}},
        "parameters": [{"path": "controller.kp", "range": [0.5, 50], "log": true}],
        "budget": {"evaluations": 5}
    }))
    .unwrap();
    assert_eq!(pid.start(), vec![5.0]);
    let cases = pid.scenarios(&[7.5]);
    assert_eq!(cases.len(), 1);
    assert_eq!(cases[0].0, "nominal");
    match cases[0].1.as_ref().unwrap().law {
        sim_engine::Law::Pid(g) => assert_eq!(g.kp, 7.5),
        other @ sim_engine::Law::Smc => panic!("{other:?}"),
    }
}

fn uncertain(seed: u64) -> Design {
    design(&minimal(json!({
        "cases": [{"name": "light", "overlay": {"plant": {"m": 1.5}}},
                  {"name": "stiff", "overlay": {"plant": {"k": 40000}, "gains": {"c": 50}}}],
        "uncertainty": {"parameters": {"plant.m": {"kind": "normal", "mean": 2.5, "sd": 0.2},
                                       "plant.B": {"kind": "uniform", "lo": 0.5, "hi": 1.5}},
                        "samples": 6, "seed": seed}
    })))
    .unwrap()
}

#[test]
fn cases_and_samples_expand_deterministically() {
    let (a, b, c) = (uncertain(7), uncertain(7), uncertain(8));
    assert_eq!(a, b, "the same seed, the same design");
    assert_ne!(a.cases(), c.cases(), "another seed, other samples");
    let names: Vec<&str> = a.cases().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "light", "stiff", "mc-0", "mc-1", "mc-2", "mc-3", "mc-4", "mc-5"
        ]
    );
    assert_eq!(
        a.cases()[..2],
        c.cases()[..2],
        "the named cases do not depend on it"
    );

    let scenarios = a.scenarios(&[20.0]);
    let plant = |k: usize| scenarios[k].1.as_ref().unwrap().plant;
    let gains = |k: usize| scenarios[k].1.as_ref().unwrap().gains;
    assert_eq!(plant(0).m, 1.5);
    assert_eq!(plant(1).k, 40000.0);
    // The candidate's value is set after the overlay: gains.c is the candidate's in every case.
    assert!((0..8).all(|k| gains(k).c == 20.0));
    let defaults = sim_engine::PlantParams::default();
    assert_eq!(plant(0).b, defaults.b);
    let mut masses = Vec::new();
    for k in 2..8 {
        let p = plant(k);
        assert!((0.5..=1.5).contains(&p.b), "uniform B: {}", p.b);
        assert!((p.m - 2.5).abs() < 1.0, "normal m: {}", p.m);
        assert_eq!(p.k, defaults.k, "the samples are on the base");
        masses.push(p.m);
    }
    masses.dedup();
    assert_eq!(masses.len(), 6, "every sample draws its own mass");
    // Every scenario is the same after another expansion.
    let again = b.scenarios(&[20.0]);
    for ((n1, s1), (n2, s2)) in scenarios.iter().zip(&again) {
        assert_eq!(n1, n2);
        assert_eq!(s1.as_ref().unwrap(), s2.as_ref().unwrap());
    }
}

/// A search of `gains.c` and `gains.k2` on the short base over a nominal and a heavy case, as
/// [`design_quick`] validates it; `extra` gives the fields that follow (objective, constraints,
/// budget, optimizer).
fn two_gains(extra: Value) -> Design {
    design_quick(&with_fields(
        json!({
            "base": short_base(),
            "parameters": [
                {"path": "gains.c", "range": [3, 300], "log": true},
                {"path": "gains.k2", "range": [3, 3000], "log": true}
            ],
            "cases": [{"name": "nominal"}, {"name": "heavy", "overlay": {"plant": {"m": 3.0}}}]
        }),
        extra,
    ))
}

fn search(kind: &str, seed: u64) -> DesignReport {
    let d = two_gains(json!({
        "objective": {"metric": "max_abs_error_after_transient_rad", "over": "max"},
        "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
        "budget": {"evaluations": 40},
        "optimizer": {"kind": kind, "seed": seed}
    }));
    let memo = Memo::new();
    run_design(&d, engine(&memo))
}

/// A design of the short base, validated with a step limit that keeps every run short: a run that
/// reaches it fails, and its candidate is infeasible.
fn design_quick(body: &Value) -> Design {
    let limits = Limits {
        max_steps: 20_000,
        ..Limits::default()
    };
    parse_design(&body.to_string())
        .unwrap()
        .design(&limits)
        .unwrap()
}

#[test]
fn random_and_cma_es_improve_on_the_start() {
    for kind in ["random", "cma-es"] {
        let r = search(kind, 1);
        assert_eq!(r.evaluations, 40, "{kind}");
        assert_eq!(r.history.len(), 40);
        assert_eq!(r.stopped.as_deref(), Some("budget"));
        let start = &r.history[0];
        assert_eq!(start.values, vec![100.0, 300.0], "the digital set's gains");
        assert!(start.feasible, "{kind}: the start holds: {start:?}");
        let best = &r.best;
        assert!(best.feasible, "{kind}: {best:?}");
        assert!(best.index > 0, "{kind}: the start is not the best");
        let (b, s) = (best.objective.unwrap(), start.objective.unwrap());
        assert!(b < 0.8 * s, "{kind}: best {b} against the start's {s}");
        assert_eq!(r.history[best.index].objective, best.objective);
        // The best is the smallest feasible objective of the history.
        let min = r
            .history
            .iter()
            .filter(|h| h.feasible)
            .filter_map(|h| h.objective)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(min, b, "{kind}");
        // Its cases' metrics give the objective, and its scenario runs to the same metrics.
        let worst = best
            .cases
            .iter()
            .map(|c| {
                c.metrics
                    .unwrap()
                    .tracking
                    .max_abs_error_after_transient_rad
                    .unwrap()
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(worst, b);
        let spec = seasim_api::parse_scenario(&best.scenario.to_string()).unwrap();
        assert_eq!(spec.gains.c, best.values["gains.c"]);
        let out = sim_engine::simulate(&spec.compile().unwrap().scenario, &mut ()).unwrap();
        assert_eq!(
            out.metrics.max_abs_error_after_transient_rad,
            best.cases[0]
                .metrics
                .unwrap()
                .tracking
                .max_abs_error_after_transient_rad
        );
        assert_eq!(best.constraints.len(), 1);
        assert!(best.constraints[0].satisfied);
        assert!(best.constraints[0].worst.unwrap() <= 2000.0);
    }
}

#[test]
fn a_wall_time_budget_ends_the_search_at_a_generation_boundary_with_the_same_candidates() {
    let body = |budget: Value| {
        json!({
            "base": short_base(),
            "parameters": [{"path": "gains.c", "range": [3, 300], "log": true}],
            "budget": budget,
            "optimizer": {"kind": "cma-es", "seed": 3, "population": 4}
        })
    };
    let memo = Memo::new();
    let full = run_design(
        &design_quick(&body(json!({"evaluations": 9}))),
        engine(&memo),
    );
    assert_eq!(full.stopped.as_deref(), Some("budget"));
    // A nanosecond has passed once the start point has run: the first boundary ends the search.
    let timed = design_quick(&body(json!({"evaluations": 9, "wall_time_s": 1e-9})));
    assert_eq!(timed.wall_time(), Some(std::time::Duration::from_nanos(1)));
    let cut = run_design(&timed, engine(&memo));
    assert_eq!(cut.stopped.as_deref(), Some(WALL_TIME_STOP));
    assert_eq!(cut.evaluations, 1, "the start point's generation only");
    assert_eq!(cut.history[..], full.history[..1]);
    // A budget it never reaches changes nothing.
    let roomy = design_quick(&body(json!({"evaluations": 9, "wall_time_s": 3600})));
    let same = run_design(&roomy, engine(&memo));
    assert_eq!(same.history, full.history);
    assert_eq!(same.stopped, full.stopped);
}

#[test]
fn the_same_seed_gives_the_same_report_bit_for_bit() {
    let (a, b, c) = (
        search("cma-es", 5),
        search("cma-es", 5),
        search("cma-es", 6),
    );
    let bits = |r: &DesignReport| -> Vec<Vec<u64>> {
        r.history
            .iter()
            .map(|h| {
                h.unit
                    .iter()
                    .chain(&h.values)
                    .map(|v| v.to_bits())
                    .collect()
            })
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    assert_ne!(bits(&a), bits(&c), "another seed searches elsewhere");
}

#[test]
fn infeasible_and_diverged_candidates_rank_behind_feasible_ones() {
    // Minimise the surface's slope subject to tracking: small slopes track worse.
    let d = design_quick(&json!({
        "base": short_base(),
        "parameters": [{"path": "gains.c", "range": [1, 300], "log": true}],
        "objective": {"parameter": "gains.c"},
        "constraints": ["max_abs_error_after_transient_rad <= 0.01"],
        "budget": {"evaluations": 12},
        "optimizer": {"kind": "random", "seed": 2, "population": 11}
    }));
    let memo = Memo::new();
    let r = run_design(&d, engine(&memo));
    assert_eq!(r.evaluations, 12);
    let feasible: Vec<_> = r.history.iter().filter(|h| h.feasible).collect();
    let infeasible: Vec<_> = r.history.iter().filter(|h| !h.feasible).collect();
    assert!(!feasible.is_empty() && !infeasible.is_empty(), "{r:?}");
    let worst_feasible = feasible.iter().filter_map(|h| h.value).fold(0.0, f64::max);
    for h in &infeasible {
        assert!(h.violation.is_none_or(|v| v > 0.0), "{h:?}");
        assert!(h.value.is_none_or(|v| v > worst_feasible), "{h:?}");
    }
    assert!(r.best.feasible);
    let smallest = feasible
        .iter()
        .map(|h| h.values[0])
        .fold(f64::INFINITY, f64::min);
    assert_eq!(r.best.values["gains.c"], smallest);
    assert!(r.best.constraints[0].satisfied);

    // A case that could not run makes the candidate infeasible with an infinite violation.
    let failing = run_design(&d, |s: &[Scenario]| {
        s.iter().map(|_| Err("no worker".to_string())).collect()
    });
    assert!(
        failing
            .history
            .iter()
            .all(|h| !h.feasible && h.violation.is_none())
    );
    assert_eq!(failing.best.index, 0, "ties go to the earliest");
    assert_eq!(failing.best.cases[0].status, None);
}

#[test]
fn the_example_design_validates() {
    let d = parse_design(include_str!("../../examples/design.json"))
        .unwrap()
        .design(&Limits::default())
        .unwrap();
    assert_eq!(d.cases().len(), 6, "two named cases and four samples");
    assert_eq!(d.start(), vec![100.0, 300.0]);
    assert_eq!(d.budget(), 60);
    // The two searches of docs/design.md.
    for (text, cases, budget, parameters) in [
        (include_str!("../../examples/design-1khz.json"), 3, 2000, 5),
        (include_str!("../../examples/design-vmax.json"), 3, 1000, 6),
    ] {
        let d = parse_design(text)
            .unwrap()
            .design(&Limits::default())
            .unwrap();
        assert_eq!(
            (d.cases().len(), d.budget(), d.parameters().len()),
            (cases, budget, parameters)
        );
    }
}

#[test]
fn a_search_replayed_from_its_recorded_outcomes_goes_on_as_the_original() {
    let d = two_gains(json!({
        "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
        "budget": {"evaluations": 23},
        "optimizer": {"kind": "cma-es", "seed": 3}
    }));
    let memo = Memo::new();
    let mut run = engine(&memo);
    // Driven generation by generation, each candidate's outcomes kept in the order recorded.
    let mut search = DesignSearch::new(&d);
    let mut log: Vec<(Vec<f64>, Vec<CaseOutcome>)> = Vec::new();
    let mut generations = 0;
    loop {
        let pending = search.pending();
        if pending.is_empty() {
            break;
        }
        generations += 1;
        for values in pending {
            let scenarios: Vec<Scenario> = d
                .scenarios(&values)
                .into_iter()
                .map(|(_, s)| s.unwrap())
                .collect();
            let outcomes = run(&scenarios);
            assert!(search.record(&outcomes).is_some());
            log.push((values, outcomes));
        }
    }
    assert!(
        search.record(&[]).is_none(),
        "nothing is pending at the end"
    );
    let full = search.report();
    assert_eq!(full.evaluations, 23);
    assert!(generations > 3, "{generations} generations");
    assert_eq!(
        full,
        run_design(&d, engine(&memo)),
        "the same as run_design"
    );

    // From any prefix of the log a new search asks for the original's next candidates and, fed
    // the rest, ends with the same report.
    for cut in [0, 1, 2, 7, 12, log.len() - 1, log.len()] {
        let mut replay = DesignSearch::new(&d);
        for (_, o) in &log[..cut] {
            replay.record(o).unwrap();
        }
        match log.get(cut) {
            Some((next, _)) => assert_eq!(replay.pending().first(), Some(next), "cut {cut}"),
            None => assert!(replay.pending().is_empty()),
        }
        for (_, o) in &log[cut..] {
            replay.record(o).unwrap();
        }
        assert!(replay.pending().is_empty());
        assert_eq!(replay.report(), full, "cut {cut}");
        assert_eq!(replay.stopped(), Some("budget"));
    }
}

#[test]
fn a_search_from_gains_that_diverge_ranks_them_by_how_long_they_run_and_gets_out() {
    // The paper's gains at 1 kHz diverge within the first period; lambda is the way out.
    let d = design_quick(&json!({
        "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "sampling": {"period_s": 1e-3}},
        "parameters": [{"path": "gains.lambda", "range": [1e-9, 10], "log": true}],
        "budget": {"evaluations": 30},
        "optimizer": {"kind": "cma-es", "seed": 1}
    }));
    let memo = Memo::new();
    let r = run_design(&d, engine(&memo));
    let start = &r.history[0];
    assert!(
        !start.feasible,
        "the paper's gains diverge at 1 kHz: {start:?}"
    );
    // A run that stops early is infeasible with a finite violation between 1 and 2: its
    // shortfall, so that the optimizer can tell a longer run from a shorter one.
    let diverged: Vec<_> = r.history.iter().filter(|h| !h.feasible).collect();
    for h in &diverged {
        let v = h.violation.expect("finite");
        assert!((1.0..=2.0).contains(&v), "{h:?}");
        assert_eq!(
            h.value,
            Some(seasim_api::design::INFEASIBLE_OFFSET * (1.0 + v))
        );
    }
    assert!(
        r.best.feasible,
        "the search found gains that run: {:?}",
        r.best
    );
    assert!(r.best.values["gains.lambda"] < 1e-3, "{:?}", r.best.values);
}

#[test]
fn the_window_metrics_are_exactly_those_an_empty_window_leaves_null() {
    // A run no longer than its transient, on the electromechanical plant (the motor's metrics too),
    // starting on the reference: every window metric is null, every other metric is measured.
    let spec = seasim_api::parse_scenario(
        r#"{"duration_s": 0.2, "metrics": {"transient_s": 0.5},
            "plant": {"kind": "electromechanical"}, "sampling": {"period_s": 1e-3},
            "gains": {"set": "digital"}}"#,
    )
    .unwrap();
    let out = sim_engine::simulate(&spec.compile().unwrap().scenario, &mut ()).unwrap();
    let r = seasim_api::RunResult::from_outcome(&out, None);
    for (key, v) in r.metrics.values() {
        let window = seasim_api::WINDOW_METRIC_KEYS.contains(&key);
        let always = !matches!(key, "settling_time_s" | "overshoot_rad" | "overshoot_ratio");
        if window {
            assert_eq!(v, None, "{key} is a window metric");
        } else if always {
            assert!(v.is_some(), "{key} is measured without a window");
        }
    }
    for key in seasim_api::WINDOW_METRIC_KEYS {
        assert!(seasim_api::METRIC_KEYS.contains(&key), "{key}");
    }
}
