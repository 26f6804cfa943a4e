//! Ground-plane geometry of the walking engine: a foot's pose and which foot.

/// A pose on the ground plane: position (m) and yaw (rad).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    pub fn new(x: f64, y: f64, yaw: f64) -> Pose2 {
        Pose2 { x, y, yaw }
    }

    /// `self ⊕ d`: `d` expressed in this pose's frame.
    pub fn then(&self, d: Pose2) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        Pose2 { x: self.x + c * d.x - s * d.y, y: self.y + s * d.x + c * d.y, yaw: self.yaw + d.yaw }
    }

    pub(super) fn lerp(&self, o: &Pose2, t: f64) -> Pose2 {
        Pose2 { x: self.x + (o.x - self.x) * t, y: self.y + (o.y - self.y) * t, yaw: self.yaw + (o.yaw - self.yaw) * t }
    }
}

/// Left (+1, index 0) or right (−1, index 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub(super) fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }

    pub(super) fn idx(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }

    pub(super) fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}
