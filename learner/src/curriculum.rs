//! The push-strength curriculum (`[env.<task>.push.curriculum]`): the learner raises the
//! ball's speed for every actor once the policy survives the current one. The speed travels
//! with the weights, so in sync mode every batch of a version is pushed equally hard and a run
//! stays deterministic; the checkpoint keeps it, so a resumed run goes on at its speed.

use pushback_common::config::{Config, PushCurriculum};

#[derive(Clone, Debug, PartialEq)]
pub struct Curriculum {
    cfg: PushCurriculum,
    /// m/s, for the next version's batches.
    speed: f32,
    /// Updates since the last change (or the start).
    since: u32,
}

/// What a checkpoint keeps of it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurriculumState {
    pub speed: f32,
    pub since: u32,
}

impl Curriculum {
    /// The run's curriculum, if its task pushes and the curriculum is on; from `restored` when
    /// resuming (clamped into the configured range, which a changed config may have moved).
    pub fn for_run(cfg: &Config, restored: Option<CurriculumState>) -> Option<Curriculum> {
        let push = &cfg.env.humanoid(cfg.task)?.push;
        let c = &push.curriculum;
        if !(push.enabled && c.enabled) {
            return None;
        }
        let (speed, since) = match restored {
            Some(s) => (s.speed.clamp(c.start, c.ceiling), s.since),
            None => (c.start, 0),
        };
        Some(Curriculum { cfg: c.clone(), speed, since })
    }

    pub fn speed(&self) -> f32 {
        self.speed
    }

    pub fn state(&self) -> CurriculumState {
        CurriculumState { speed: self.speed, since: self.since }
    }

    /// After an update whose fall window read `steps_per_fall`: promotes when it reached the
    /// threshold and the window has had `min_updates` updates at this speed. Returns the new
    /// speed when it changed.
    pub fn after_update(&mut self, steps_per_fall: f64) -> Option<f32> {
        self.since = self.since.saturating_add(1);
        let ready = self.since >= self.cfg.min_updates && steps_per_fall >= self.cfg.promote_steps_per_fall;
        if !ready || self.speed >= self.cfg.ceiling {
            return None;
        }
        self.speed = (self.speed + self.cfg.step).min(self.cfg.ceiling);
        self.since = 0;
        Some(self.speed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushback_common::task::Task;

    fn rau(start: f32, ceiling: f32, step: f32) -> Config {
        let mut c = Config::preset(Task::Rau);
        let cur = &mut c.env.rau.push.curriculum;
        *cur = PushCurriculum { enabled: true, start, ceiling, step, promote_steps_per_fall: 1000.0, min_updates: 3 };
        c
    }

    #[test]
    fn the_speed_rises_only_after_the_window_refills_and_stops_at_the_ceiling() {
        let mut c = Curriculum::for_run(&rau(40.0, 45.0, 2.0), None).unwrap();
        assert_eq!(c.speed(), 40.0);
        // Survived, but the window has not had 3 updates at 40 yet.
        assert_eq!(c.after_update(5000.0), None);
        assert_eq!(c.after_update(5000.0), None);
        assert_eq!(c.after_update(5000.0), Some(42.0));
        // Falling too often: no promotion however long it waits.
        for _ in 0..10 {
            assert_eq!(c.after_update(999.0), None);
        }
        assert_eq!(c.after_update(1000.0), Some(44.0));
        for _ in 0..2 {
            assert_eq!(c.after_update(1e9), None);
        }
        assert_eq!(c.after_update(1e9), Some(45.0), "the last step is cut at the ceiling");
        for _ in 0..10 {
            assert_eq!(c.after_update(1e9), None);
        }
        assert_eq!(c.speed(), 45.0);
    }

    #[test]
    fn a_resumed_run_goes_on_from_its_state_and_off_means_none() {
        let cfg = rau(40.0, 60.0, 5.0);
        let mut a = Curriculum::for_run(&cfg, None).unwrap();
        for _ in 0..3 {
            a.after_update(1e9);
        }
        a.after_update(1e9);
        let mut b = Curriculum::for_run(&cfg, Some(a.state())).unwrap();
        assert_eq!(b, a);
        assert_eq!((a.after_update(1e9), b.after_update(1e9)), (None, None));
        assert_eq!((a.after_update(1e9), b.after_update(1e9)), (Some(50.0), Some(50.0)));
        // A state outside a changed config's range is clamped into it.
        let narrower = rau(40.0, 48.0, 5.0);
        assert_eq!(Curriculum::for_run(&narrower, Some(a.state())).unwrap().speed(), 48.0);
        assert_eq!(Curriculum::for_run(&Config::preset(Task::Rau), None), None);
        let mut off = rau(40.0, 60.0, 5.0);
        off.env.rau.push.enabled = false;
        assert_eq!(Curriculum::for_run(&off, None), None);
        assert_eq!(Curriculum::for_run(&Config::preset(Task::Cartpole), None), None);
    }
}
