//! The env spec: what an actor runs, condensed into a hash the learner can compare.

/// Describes an environment well enough that two builds computing the same hash step the same
/// observations and actions.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    pub task: String,
    pub obs_names: Vec<String>,
    pub action_names: Vec<String>,
    /// The env section of the resolved config, as canonical TOML.
    pub env_config_toml: String,
    /// Bumped whenever an env's dynamics, observation or reward change meaning.
    pub dynamics_version: u32,
}

impl EnvSpec {
    pub fn obs_dim(&self) -> usize {
        self.obs_names.len()
    }

    pub fn act_dim(&self) -> usize {
        self.action_names.len()
    }

    /// FNV-1a over every field, with separators, so it is stable across processes and machines.
    pub fn hash(&self) -> u64 {
        let mut h = Fnv1a::default();
        h.write(self.task.as_bytes());
        h.write(&self.dynamics_version.to_le_bytes());
        for n in &self.obs_names {
            h.write(b"\x1fobs:");
            h.write(n.as_bytes());
        }
        for n in &self.action_names {
            h.write(b"\x1fact:");
            h.write(n.as_bytes());
        }
        h.write(b"\x1fcfg:");
        h.write(self.env_config_toml.as_bytes());
        h.0
    }
}

/// 64-bit FNV-1a: tiny, dependency-free and identical everywhere.
pub struct Fnv1a(pub u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> EnvSpec {
        EnvSpec {
            task: "cartpole".into(),
            obs_names: vec!["x".into(), "v".into()],
            action_names: vec!["force".into()],
            env_config_toml: "a = 1\n".into(),
            dynamics_version: 1,
        }
    }

    #[test]
    fn hash_is_stable_and_sensitive() {
        // FNV-1a of the empty input is the offset basis (reference value from the FNV spec).
        assert_eq!(Fnv1a::default().0, 0xcbf29ce484222325);
        let a = spec();
        assert_eq!(a.hash(), spec().hash());
        let mut b = spec();
        b.env_config_toml = "a = 2\n".into();
        assert_ne!(a.hash(), b.hash());
        let mut c = spec();
        c.obs_names.swap(0, 1);
        assert_ne!(a.hash(), c.hash());
    }
}
