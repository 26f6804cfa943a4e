use super::*;
use pushback_common::config::Config;

fn opts(workers: usize, speeds: Vec<f32>) -> CapabilityOptions {
    CapabilityOptions {
        policy: PolicyChoice::Baseline(Box::new(Config::preset(Task::Walk))),
        directions: 4,
        speeds,
        trials: 3,
        seed: 5,
        settle_s: 3.0,
        hold_s: 3.0,
        workers: Some(workers),
        progress: false,
    }
}

/// One and two workers give the same map; weak pushes are survived, each push lands, the
/// measured impulse grows with the ball's speed, and a direction whose speeds stop
/// recovering stops running.
#[test]
fn single_push_trials_are_deterministic_and_weak_pushes_are_survived() {
    let one = capability(&opts(1, vec![15.0, 180.0, 200.0, 220.0])).unwrap();
    let two = capability(&opts(2, vec![15.0, 180.0, 200.0, 220.0])).unwrap();
    assert_eq!(one, two);
    assert_eq!(one.directions.iter().map(|d| d.alpha_deg).collect::<Vec<_>>(), vec![0.0, 90.0, 180.0, -90.0]);
    for d in &one.directions {
        let weak = &d.cells[0];
        assert_eq!((weak.trials, weak.recovered, weak.missed, weak.fell_before), (3, 3, 0, 0), "{d:?}");
        assert!(weak.impulse > 0.3, "a 15 m/s ball delivered {} N·s", weak.impulse);
        let strong = &d.cells[1];
        assert_eq!(strong.trials, 3, "{d:?}");
        assert!(strong.impulse > 5.0 * weak.impulse, "{d:?}");
        if d.cells.len() == 3 {
            assert_eq!(d.stopped_at, Some(220.0), "two speeds without a recovery stop the direction: {d:?}");
            assert!(d.cells[1].recovered == 0 && d.cells[2].recovered == 0);
        }
        assert!(d.half_speed.point().is_some(), "{d:?}");
    }
    assert!(
        one.directions.iter().any(|d| d.stopped_at.is_some()),
        "a 180-200 m/s ball toppled the walking engine from no side: {one:?}"
    );
    // The robot is recorded (and left out for the simulator's NAO, as in maps from before
    // profiles), so a kept map of one robot is not reused for the other.
    assert_eq!(one.profile, Profile::Simspark);
    let json = serde_json::to_string(&one).unwrap();
    assert!(!json.contains("profile"), "{json}");
    let real = CapabilityMap { profile: Profile::NaoV5, ..one };
    let json = serde_json::to_string(&real).unwrap();
    assert!(json.contains(r#""profile":"nao-v5""#), "{json}");
    // serde_json's default float parsing may be one ulp off, so the cells are left out.
    let back = serde_json::from_str::<CapabilityMap>(&json).unwrap();
    assert_eq!(back.directions.len(), real.directions.len());
    assert_eq!(CapabilityMap { directions: vec![], ..back }, CapabilityMap { directions: vec![], ..real });
}

#[test]
fn impossible_maps_are_refused_with_the_setting_named() {
    type Breaks = fn(&mut CapabilityOptions);
    let cases: [(Breaks, &str); 6] = [
        (|o| o.directions = 0, "--directions is 0"),
        (|o| o.trials = 0, "--trials"),
        (|o| o.speeds.clear(), "--speeds is empty"),
        (|o| o.speeds = vec![30.0, 20.0], "ascending"),
        (|o| o.speeds = vec![f32::NAN], "not a positive speed"),
        (|o| o.hold_s = -1.0, "--hold"),
    ];
    for (break_it, says) in cases {
        let mut o = opts(1, vec![20.0]);
        break_it(&mut o);
        let e = capability(&o).unwrap_err().to_string();
        assert!(e.contains(says), "{e}");
    }
}

#[test]
fn speed_maps_to_impulse_through_the_measured_cells() {
    let pts = [(20.0, 1.0), (40.0, 2.0), (60.0, 4.0)];
    assert_eq!(interpolate(&pts, 30.0), 1.5);
    assert_eq!(interpolate(&pts, 50.0), 3.0);
    assert_eq!(interpolate(&pts, 10.0), 1.0);
    assert_eq!(interpolate(&pts, 70.0), 4.0);
}
