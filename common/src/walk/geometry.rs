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

/// One value per foot: what the walking engine and its measurements hold twice.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PerFoot<T> {
    pub left: T,
    pub right: T,
}

impl<T> PerFoot<T> {
    pub fn new(left: T, right: T) -> PerFoot<T> {
        PerFoot { left, right }
    }

    /// Left, then right.
    pub fn sides() -> [Side; 2] {
        [Side::Left, Side::Right]
    }
}

impl<T> std::ops::Index<Side> for PerFoot<T> {
    type Output = T;

    fn index(&self, side: Side) -> &T {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

impl<T> std::ops::IndexMut<Side> for PerFoot<T> {
    fn index_mut(&mut self, side: Side) -> &mut T {
        match side {
            Side::Left => &mut self.left,
            Side::Right => &mut self.right,
        }
    }
}
