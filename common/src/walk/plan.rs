//! The footstep plan: phases of double support (the ZMP slides from one foot to the next),
//! single support (one foot swings to its landing pose) and standing, kept ahead of the
//! preview horizon. Each landing follows from the support foot and the step's speed: the body
//! advances vx·T per step; sideways and turning steps open with the foot on the side of the
//! motion and close with the other, so the feet never cross. A zero command decelerates, closes
//! the feet and shifts the weight back to the middle. Only phases not yet started are replanned.

use super::geometry::{Pose2, Side};
use crate::config::{WalkCommand, WalkConfig};
use std::collections::VecDeque;

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Phase {
    /// Both feet down; the ZMP moves linearly `from` → `to`.
    Shift { from: [f64; 2], to: [f64; 2], ticks: usize, before_swing: bool },
    /// `support` carries the robot; the other foot travels `from` → `to`.
    Swing { support: Side, from: Pose2, to: Pose2, zmp: [f64; 2], speed: WalkCommand, ticks: usize },
    /// Standing with the ZMP at `at` until the command changes.
    Stand { at: [f64; 2] },
}

impl Phase {
    pub(super) fn ticks(&self) -> usize {
        match self {
            Phase::Shift { ticks, .. } | Phase::Swing { ticks, .. } => *ticks,
            Phase::Stand { .. } => usize::MAX,
        }
    }

    /// The reference ZMP at local tick `i` (1..=ticks).
    pub(super) fn zmp_at(&self, i: usize) -> [f64; 2] {
        match *self {
            Phase::Shift { from, to, ticks, .. } => {
                let a = (i as f64 / ticks as f64).min(1.0);
                [from[0] + (to[0] - from[0]) * a, from[1] + (to[1] - from[1]) * a]
            }
            Phase::Swing { zmp, .. } => zmp,
            Phase::Stand { at } => at,
        }
    }
}

/// What the engine asks of the plan when it extends it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Request {
    /// The (clamped) command.
    pub command: WalkCommand,
    /// Ticks the plan must cover ahead of now (the preview horizon + 1).
    pub horizon: usize,
    /// Still blending into the posture: no first step yet.
    pub ramping: bool,
    /// Turn rate added to the planned steps to hold the heading, rad/s.
    pub heading_correction: f32,
}

pub(super) struct FootstepPlan {
    cfg: WalkConfig,
    dt: f64,
    pub(super) phases: VecDeque<Phase>,
    /// Ticks spent in the front phase.
    pub(super) elapsed: usize,
    /// Landed foot poses (odometry frame), left and right.
    pub(super) feet: [Pose2; 2],
}

impl FootstepPlan {
    pub(super) fn new(cfg: &WalkConfig, dt: f64) -> FootstepPlan {
        let mut p =
            FootstepPlan { cfg: cfg.clone(), dt, phases: VecDeque::new(), elapsed: 0, feet: [Pose2::default(); 2] };
        p.reset();
        p
    }

    /// Standing with the feet side by side at the origin.
    pub(super) fn reset(&mut self) {
        let w = self.cfg.foot_separation as f64 / 2.0;
        self.feet = [Pose2::new(0.0, w, 0.0), Pose2::new(0.0, -w, 0.0)];
        let mid = self.mid_zmp(&self.feet);
        self.phases.clear();
        self.phases.push_back(Phase::Stand { at: mid });
        self.elapsed = 0;
    }

    /// True while standing still with no step planned.
    pub(super) fn standing(&self) -> bool {
        matches!(self.phases.front(), Some(Phase::Stand { .. })) && self.phases.len() == 1
    }

    pub(super) fn ticks_of(&self, seconds: f64) -> usize {
        ((seconds / self.dt).round() as usize).max(1)
    }

    pub(super) fn zmp_of(&self, side: Side, foot: &Pose2) -> [f64; 2] {
        let p = foot.then(Pose2::new(self.cfg.zmp_offset_x as f64, -side.sign() * self.cfg.zmp_inset_y as f64, 0.0));
        [p.x, p.y]
    }

    pub(super) fn mid_zmp(&self, feet: &[Pose2; 2]) -> [f64; 2] {
        let a = feet[0].then(Pose2::new(self.cfg.zmp_offset_x as f64, 0.0, 0.0));
        let b = feet[1].then(Pose2::new(self.cfg.zmp_offset_x as f64, 0.0, 0.0));
        [(a.x + b.x) / 2.0, (a.y + b.y) / 2.0]
    }

    /// Where the `swing` foot lands when the support foot stands at `s`, walking `c` for one
    /// step (`None`: side by side, the stop step).
    fn landing(&self, swing: Side, s: &Pose2, c: Option<WalkCommand>) -> Pose2 {
        let w = self.cfg.foot_separation as f64 / 2.0;
        let sign = swing.sign();
        let centre = s.then(Pose2::new(0.0, sign * w, 0.0));
        let Some(c) = c else {
            return centre.then(Pose2::new(0.0, sign * w, 0.0));
        };
        let t = self.cfg.step_period as f64;
        let dy = if c.vy as f64 * sign > 0.0 { 2.0 * c.vy as f64 * t } else { 0.0 };
        let dyaw = if c.omega as f64 * sign > 0.0 { 2.0 * c.omega as f64 * t } else { 0.0 };
        centre.then(Pose2::new(c.vx as f64 * t, dy, dyaw)).then(Pose2::new(0.0, sign * w, 0.0))
    }

    /// Rebuilds every phase not yet started (a started swing keeps its landing; a started shift
    /// keeps the swing it leads into).
    pub(super) fn replan(&mut self, req: &Request) {
        let keep = match (self.phases.front(), self.phases.get(1)) {
            (Some(Phase::Shift { before_swing: true, .. }), Some(Phase::Swing { .. })) => 2,
            (Some(Phase::Stand { .. }), _) | (None, _) => 0,
            _ => 1,
        };
        if keep == 0 {
            self.elapsed = 0;
        }
        self.phases.truncate(keep);
        self.extend(req);
    }

    /// The state once the whole plan has run: feet, ZMP, the next support foot (`None` when
    /// standing) and the speed of the last planned step.
    fn end_state(&self) -> ([Pose2; 2], [f64; 2], Option<Side>, WalkCommand) {
        let mut feet = self.feet;
        let mut zmp = self.mid_zmp(&feet);
        let mut support = None;
        let mut speed = WalkCommand::default();
        for p in &self.phases {
            match *p {
                Phase::Shift { to, before_swing, .. } => {
                    zmp = to;
                    if !before_swing {
                        support = None;
                        speed = WalkCommand::default();
                    }
                }
                Phase::Swing { support: s, to, speed: v, .. } => {
                    feet[s.other().idx()] = to;
                    support = Some(s.other());
                    speed = v;
                }
                Phase::Stand { at } => zmp = at,
            }
        }
        (feet, zmp, support, speed)
    }

    /// Appends phases until the plan covers the preview horizon or ends standing. Each step's
    /// speed moves toward the command within the acceleration limits; a zero command decelerates,
    /// closes the feet and shifts the weight back to the middle.
    pub(super) fn extend(&mut self, req: &Request) {
        if matches!(self.phases.back(), Some(Phase::Stand { .. })) {
            return;
        }
        let (mut feet, mut zmp, mut support, mut speed) = self.end_state();
        let t = self.cfg.step_period as f64;
        let ds = self.ticks_of(t * self.cfg.double_support_ratio as f64);
        let ss = self.ticks_of(t * (1.0 - self.cfg.double_support_ratio as f64));
        let start_stop = self.ticks_of(self.cfg.start_stop_duration as f64);
        let mut covered: usize =
            self.phases.iter().map(|p| p.ticks()).fold(0usize, |a, b| a.saturating_add(b)).saturating_sub(self.elapsed);
        let horizon = req.horizon;
        let target = if req.ramping && support.is_none() { WalkCommand::default() } else { req.command };
        let dv = self.cfg.max_acceleration * t as f32;
        let dw = self.cfg.max_angular_acceleration * t as f32;
        let toward = |from: f32, to: f32, d: f32| from + (to - from).clamp(-d, d);
        while covered < horizon {
            let next = WalkCommand {
                vx: toward(speed.vx, target.vx, dv),
                vy: toward(speed.vy, target.vy, dv),
                omega: toward(speed.omega, target.omega, dw),
            };
            let moving = next.vx.abs() > 1e-4 || next.vy.abs() > 1e-4 || next.omega.abs() > 1e-4;
            let Some(s) = support.filter(|_| moving || !is_zero(&target)).or_else(|| {
                // Starting: the first swing goes toward the sideways or turning motion.
                moving.then_some(if next.vy < 0.0 || (next.vy == 0.0 && next.omega < 0.0) {
                    Side::Left
                } else {
                    Side::Right
                })
            }) else {
                // Stopped: close the feet if a step left them apart, then back to the middle.
                if let Some(s) = support {
                    let swing = s.other();
                    let to = self.landing(swing, &feet[s.idx()], None);
                    let from = feet[swing.idx()];
                    if (to.x - from.x).hypot(to.y - from.y) + (to.yaw - from.yaw).abs() > 1e-3 {
                        let z = self.zmp_of(s, &feet[s.idx()]);
                        self.phases.push_back(Phase::Shift { from: zmp, to: z, ticks: ds, before_swing: true });
                        self.phases.push_back(Phase::Swing { support: s, from, to, zmp: z, speed: next, ticks: ss });
                        feet[swing.idx()] = to;
                        zmp = z;
                    }
                    let mid = self.mid_zmp(&feet);
                    self.phases.push_back(Phase::Shift { from: zmp, to: mid, ticks: start_stop, before_swing: false });
                    zmp = mid;
                }
                self.phases.push_back(Phase::Stand { at: zmp });
                return;
            };
            let shift = if support.is_none() { start_stop } else { ds };
            let z = self.zmp_of(s, &feet[s.idx()]);
            self.phases.push_back(Phase::Shift { from: zmp, to: z, ticks: shift, before_swing: true });
            let swing = s.other();
            let mut step = next;
            step.omega += req.heading_correction;
            let to = self.landing(swing, &feet[s.idx()], Some(step));
            self.phases.push_back(Phase::Swing {
                support: s,
                from: feet[swing.idx()],
                to,
                zmp: z,
                speed: next,
                ticks: ss,
            });
            covered += shift + ss;
            feet[swing.idx()] = to;
            zmp = z;
            support = Some(swing);
            speed = next;
        }
    }

    /// The reference ZMP for the next `horizon` ticks. A phase occupies local ticks 1..=ticks;
    /// `elapsed` of the front phase are done; `fallback` pads a plan that ends early.
    pub(super) fn fill_refs(&self, refs: &mut [Vec<f64>; 2], n: usize, fallback: [f64; 2]) {
        let [rx, ry] = refs;
        rx.clear();
        ry.clear();
        let mut local = self.elapsed + 1;
        let mut phases = self.phases.iter();
        let mut cur = phases.next();
        while rx.len() < n {
            let Some(p) = cur else { break };
            if local > p.ticks() {
                local -= p.ticks();
                cur = phases.next();
                continue;
            }
            let z = p.zmp_at(local);
            rx.push(z[0]);
            ry.push(z[1]);
            local += 1;
        }
        // A plan ends standing or covers the horizon; pad defensively with the last value.
        while rx.len() < n {
            let (x, y) = (*rx.last().unwrap_or(&fallback[0]), *ry.last().unwrap_or(&fallback[1]));
            rx.push(x);
            ry.push(y);
        }
    }

    /// Foot poses now (the swing foot in flight) and each foot's lift above the ground.
    pub(super) fn current_feet(&self) -> ([Pose2; 2], [f64; 2]) {
        let mut feet = self.feet;
        let mut lift = [0.0; 2];
        if let Some(Phase::Swing { support, from, to, ticks, .. }) = self.phases.front() {
            let s = (self.elapsed as f64 / *ticks as f64).clamp(0.0, 1.0);
            let h = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let i = support.other().idx();
            feet[i] = from.lerp(to, h);
            lift[i] = self.cfg.step_height as f64 * (1.0 - (std::f64::consts::TAU * s).cos()) / 2.0;
        }
        (feet, lift)
    }

    /// One tick of the front phase has passed.
    pub(super) fn tick(&mut self) {
        self.elapsed += 1;
    }

    /// If the front phase is over, lands its swing foot and moves on; returns whether a new
    /// step begins (the engine then replans, else extends).
    pub(super) fn finish_phase(&mut self) -> Option<bool> {
        let front = self.phases.front().copied()?;
        if self.elapsed < front.ticks() {
            return None;
        }
        if let Phase::Swing { support, to, .. } = front {
            self.feet[support.other().idx()] = to;
        }
        self.phases.pop_front();
        self.elapsed = 0;
        if self.phases.is_empty() {
            let mid = self.mid_zmp(&self.feet);
            self.phases.push_back(Phase::Stand { at: mid });
        }
        Some(matches!(self.phases.front(), Some(Phase::Shift { before_swing: true, .. })))
    }
}

pub(super) fn is_zero(c: &WalkCommand) -> bool {
    c.vx.abs() <= 1e-4 && c.vy.abs() <= 1e-4 && c.omega.abs() <= 1e-4
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DT: f64 = 0.02;

    /// `other` expressed in `frame`'s coordinates.
    fn relative(frame: &Pose2, other: &Pose2) -> Pose2 {
        let (s, c) = frame.yaw.sin_cos();
        let (dx, dy) = (other.x - frame.x, other.y - frame.y);
        Pose2::new(c * dx + s * dy, -s * dx + c * dy, other.yaw - frame.yaw)
    }

    /// Drives the plan as the engine does (no posture ramp, no heading correction), each
    /// command for its ticks, checking after every landing and every (re)plan.
    fn drive(cfg: &WalkConfig, segments: &[(WalkCommand, usize)]) -> FootstepPlan {
        let mut plan = FootstepPlan::new(cfg, DT);
        let horizon = (cfg.preview_horizon as f64 / DT).round() as usize + 1;
        let req = |command| Request { command, horizon, ramping: false, heading_correction: 0.0 };
        let mut refs = [Vec::new(), Vec::new()];
        let covers = |p: &FootstepPlan| {
            let ahead = p.phases.iter().map(|f| f.ticks()).fold(0usize, |a, b| a.saturating_add(b)) - p.elapsed;
            matches!(p.phases.back(), Some(Phase::Stand { .. })) || ahead >= horizon
        };
        let mut current = WalkCommand::default();
        for &(cmd, ticks) in segments {
            if cmd != current {
                current = cmd;
                plan.replan(&req(cmd));
                assert!(covers(&plan), "a replan leaves the horizon uncovered");
            }
            for _ in 0..ticks {
                if plan.standing() && !is_zero(&cmd) {
                    plan.replan(&req(cmd));
                }
                plan.fill_refs(&mut refs, horizon - 1, [0.0; 2]);
                assert_eq!(refs[0].len(), horizon - 1);
                plan.tick();
                let landed = plan.finish_phase();
                match landed {
                    Some(true) => plan.replan(&req(cmd)),
                    Some(false) => plan.extend(&req(cmd)),
                    None => continue,
                }
                // Each (re)plan reaches past the preview horizon or ends standing.
                assert!(covers(&plan), "the plan does not cover the preview horizon: {:?}", plan.phases);
                let [l, r] = plan.feet;
                let (lr, rl) = (relative(&r, &l), relative(&l, &r));
                assert!(lr.y > 0.0 && rl.y < 0.0, "the feet crossed: left {l:?}, right {r:?}");
            }
        }
        plan
    }

    fn command(cfg: &WalkConfig) -> impl Strategy<Value = WalkCommand> {
        let (vx, vy, w) = (cfg.min_vx..=cfg.max_vx, -cfg.max_vy..=cfg.max_vy, -cfg.max_omega..=cfg.max_omega);
        (vx, vy, w).prop_map(|(vx, vy, omega)| WalkCommand { vx, vy, omega })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Any command sequence within the limits: feet never cross, the plan always covers the
        /// horizon, and a zero command brings the robot to a stand with the feet side by side.
        #[test]
        fn plans_keep_the_feet_apart_cover_the_horizon_and_come_to_a_stand(
            segments in proptest::collection::vec((command(&WalkConfig::default()), 10usize..150), 1..5)
        ) {
            let cfg = WalkConfig::default();
            let mut all = segments.clone();
            // Ten seconds of zero command: the slowest deceleration takes a few steps.
            all.push((WalkCommand::default(), 500));
            let plan = drive(&cfg, &all);
            prop_assert!(plan.standing(), "still stepping after 10 s of a zero command: {:?}", plan.phases);
            let [l, r] = plan.feet;
            let rel = relative(&r, &l);
            // Within the planner's own tolerance: a closing step shorter than 1 mm is skipped.
            let off = rel.x.hypot(rel.y - cfg.foot_separation as f64) + rel.yaw.abs();
            prop_assert!(off <= 1e-3 + 1e-9, "the feet did not close side by side: {rel:?}");
        }
    }

    #[test]
    fn a_plan_at_rest_stays_standing() {
        let plan = drive(&WalkConfig::default(), &[(WalkCommand::default(), 100)]);
        assert!(plan.standing());
    }
}
