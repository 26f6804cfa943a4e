//! What changed between two configs, key by key: a resumed run whose flags or file differ from
//! the `config.toml` it started with says so instead of silently training on other settings.

use super::Config;

/// `path: old -> new` for every key whose value differs (a key only one side has shows
/// `(unset)` on the other), sorted by path.
pub fn diff(old: &Config, new: &Config) -> Vec<String> {
    let (a, b) = (flatten(old), flatten(new));
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let show = |v: Option<&String>| v.cloned().unwrap_or_else(|| "(unset)".into());
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k}: {} -> {}", show(a.get(k)), show(b.get(k))))
        .collect()
}

fn flatten(c: &Config) -> std::collections::BTreeMap<String, String> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut std::collections::BTreeMap<String, String>) {
        for (k, v) in t {
            let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(inner) => walk(&path, inner, out),
                other => {
                    out.insert(path, other.to_string());
                }
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    let table = toml::Table::try_from(c).expect("config is plain data and always serialises");
    walk("", &table, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Task;

    #[test]
    fn the_diff_names_each_changed_key_with_both_values() {
        let old = Config::preset(Task::Ras);
        assert!(diff(&old, &old).is_empty());
        let mut new = old.clone();
        new.total_timesteps = 5_000_000;
        new.ppo.learning_rate = 1e-4;
        new.learner.threads = Some(1);
        assert_eq!(
            diff(&old, &new),
            [
                "learner.threads: (unset) -> 1",
                "ppo.learning_rate: 0.0003 -> 0.0001",
                "total_timesteps: 1000000 -> 5000000"
            ]
        );
    }
}
