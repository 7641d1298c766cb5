//! Scenario sweeps: `sweep:` in a scenario names fields of that scenario by
//! path and lists values for each; the scenario becomes one scenario per
//! combination (the first key outermost), each validated as if written out.
//!
//! ```yaml
//! scenarios:
//!   - name: kick
//!     events:
//!       - kick: { t: 6.0, delta_omega: 2.2 }
//!       - sensor: { rate_hz: 10 }
//!     sweep:
//!       events[0].kick.delta_omega: [0.5, 1, 2, 4]
//!       events[1].sensor.rate_hz: [10, 5, 2]
//! ```
//!
//! gives `kick-delta_omega0p5-rate_hz10`, `kick-delta_omega0p5-rate_hz5`, …
//! (in a name `.` becomes `p` and `-` becomes `m`). A path must name a field
//! the scenario already has (its base value), so that every swept field is
//! visible where it is used.

use super::ScenarioCfg;
use crate::problems::Validator;
use serde_yaml::Value;

/// The most scenarios one sweep may make.
pub const MAX_CELLS: usize = 1_000;

/// One step of a path: a map key or a list index.
enum Step {
    Key(String),
    Index(usize),
}

fn parse_path(path: &str) -> Option<Vec<Step>> {
    let mut steps = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() {
            return None;
        }
        steps.push(Step::Key(key.to_string()));
        while let Some(r) = rest.strip_prefix('[') {
            let end = r.find(']')?;
            steps.push(Step::Index(r[..end].parse().ok()?));
            rest = &r[end + 1..];
        }
        if !rest.is_empty() {
            return None;
        }
    }
    Some(steps)
}

fn at<'v>(v: &'v mut Value, steps: &[Step]) -> Option<&'v mut Value> {
    let mut cur = v;
    for s in steps {
        cur = match s {
            Step::Key(k) => cur.as_mapping_mut()?.get_mut(Value::String(k.clone()))?,
            Step::Index(i) => cur.as_sequence_mut()?.get_mut(*i)?,
        };
    }
    Some(cur)
}

/// A value as a name part: `0.5` → `0p5`, `-1` → `m1`.
fn name_part(v: &Value) -> String {
    let s = match v {
        Value::Number(n) => n.to_string(),
        Value::String(s) => s.clone(),
        Value::Bool(b) => b.to_string(),
        _ => "value".into(),
    };
    s.replace('.', "p").replace('-', "m").to_lowercase()
}

fn show(v: &Value) -> String {
    match v {
        Value::Number(n) => n.to_string(),
        Value::String(s) => s.clone(),
        Value::Bool(b) => b.to_string(),
        _ => "?".into(),
    }
}

/// The scenarios a scenario stands for: itself without a `sweep`, else one per
/// combination of the swept values. Problems are reported at
/// `scenarios[i].sweep.<path>`; on any, the scenario is kept as written.
pub(crate) fn expand(
    v: &mut Validator<'_>,
    i: usize,
    raw: Option<&Value>,
    cfg: &ScenarioCfg,
) -> Vec<ScenarioCfg> {
    let (Some(sweep), Some(raw)) = (&cfg.sweep, raw) else {
        return vec![cfg.clone()];
    };
    let mut base = raw.clone();
    if let Some(m) = base.as_mapping_mut() {
        m.remove(Value::String("sweep".into()));
    }
    let mut axes: Vec<(String, Vec<Step>, Vec<Value>)> = Vec::new();
    let mut ok = true;
    for (key, values) in sweep {
        let key_s = key.as_str().unwrap_or("?").to_string();
        let where_ = format!("scenarios[{i}].sweep.{key_s}");
        let Some(steps) = parse_path(&key_s) else {
            v.problem(
                &where_,
                format!("`{key_s}` is not a path: write fields and list indices as in `events[0].kick.delta_omega`"),
            );
            ok = false;
            continue;
        };
        if at(&mut base, &steps).is_none() {
            v.problem(
                &where_,
                format!("the scenario has no `{key_s}`: write the field with its base value in the scenario first"),
            );
            ok = false;
            continue;
        }
        let list: Vec<Value> = match values {
            Value::Sequence(s) if !s.is_empty() => s.clone(),
            _ => {
                v.problem(&where_, "is not a list of values: write e.g. [0.5, 1, 2]");
                ok = false;
                continue;
            }
        };
        if let Some(bad) = list
            .iter()
            .find(|x| !matches!(x, Value::Number(_) | Value::String(_) | Value::Bool(_)))
        {
            v.problem(
                &where_,
                format!("{bad:?} is not a number, string or boolean"),
            );
            ok = false;
            continue;
        }
        axes.push((key_s, steps, list));
    }
    if !ok || axes.is_empty() {
        let mut c = cfg.clone();
        c.sweep = None;
        return vec![c];
    }
    let total = axes
        .iter()
        .try_fold(1usize, |t, a| t.checked_mul(a.2.len()))
        .unwrap_or(usize::MAX);
    if total > MAX_CELLS {
        v.problem(
            &format!("scenarios[{i}].sweep"),
            format!("makes {total} scenarios: at most {MAX_CELLS} (sweep fewer values or split the experiment)"),
        );
        let mut c = cfg.clone();
        c.sweep = None;
        return vec![c];
    }
    let mut out = Vec::with_capacity(total);
    for mut k in 0..total {
        // Mixed radix, last axis fastest.
        let mut picks = vec![0; axes.len()];
        for (a, axis) in axes.iter().enumerate().rev() {
            picks[a] = k % axis.2.len();
            k /= axis.2.len();
        }
        let mut value = base.clone();
        let (mut name, mut what) = (cfg.name.clone(), Vec::new());
        for ((key, steps, list), &p) in axes.iter().zip(&picks) {
            if let Some(slot) = at(&mut value, steps) {
                *slot = list[p].clone();
            }
            let leaf = key.rsplit('.').next().unwrap_or(key);
            let leaf = leaf.split('[').next().unwrap_or(leaf);
            name.push_str(&format!("-{leaf}{}", name_part(&list[p])));
            what.push(format!("{leaf} = {}", show(&list[p])));
        }
        match serde_yaml::from_value::<ScenarioCfg>(value) {
            Ok(mut c) => {
                c.name = name;
                let d = c.description.take().unwrap_or_default();
                let d = d.trim_end_matches('.').to_string();
                c.description = Some(if d.is_empty() {
                    format!("{}.", what.join(", "))
                } else {
                    format!("{d}; {}.", what.join(", "))
                });
                c.sweep = None;
                out.push(c);
            }
            Err(e) => {
                v.problem(
                    &format!("scenarios[{i}].sweep"),
                    format!("a swept value does not fit its field: {e}"),
                );
                let mut c = cfg.clone();
                c.sweep = None;
                return vec![c];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_and_names() {
        assert!(parse_path("events[0].kick.delta_omega").is_some());
        assert!(parse_path("events[x].kick").is_none());
        assert!(parse_path(".kick").is_none());
        assert_eq!(name_part(&serde_yaml::from_str("0.5").unwrap()), "0p5");
        assert_eq!(name_part(&serde_yaml::from_str("-1").unwrap()), "m1");
    }
}
