//! Which agents to draw when there are too many: spread over the formation.

/// Up to `k` agents (0-based, sorted) spread over the formation given by the
/// references `refs` (one row per agent): farthest-point sampling from agent 1,
/// ties to the lower number. Deterministic. When the references do not tell
/// the agents apart (all equal), the agents are picked evenly by number.
pub fn spread_agents(refs: &[Vec<f64>], k: usize) -> Vec<usize> {
    let n = refs.len();
    if k >= n {
        return (0..n).collect();
    }
    if k == 0 {
        return Vec::new();
    }
    let d2 = |a: &[f64], b: &[f64]| -> f64 {
        a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>()
    };
    let mut best = vec![f64::INFINITY; n];
    let mut picked = vec![0usize];
    let mut taken = vec![false; n];
    taken[0] = true;
    while picked.len() < k {
        let last = &refs[*picked.last().expect("one picked")];
        let mut arg = None;
        let mut far = -1.0;
        for i in 0..n {
            if taken[i] {
                continue;
            }
            let d = d2(&refs[i], last);
            if d.is_finite() && d < best[i] {
                best[i] = d;
            }
            if best[i] > far {
                far = best[i];
                arg = Some(i);
            }
        }
        match arg {
            Some(i) if far > 0.0 && far.is_finite() => {
                taken[i] = true;
                picked.push(i);
            }
            _ => break,
        }
    }
    if picked.len() < k {
        // The remaining agents coincide with picked ones: fill evenly by number.
        let need = k - picked.len();
        let rest: Vec<usize> = (0..n).filter(|i| !taken[*i]).collect();
        for j in 0..need {
            picked.push(rest[j * rest.len() / need]);
        }
    }
    picked.sort_unstable();
    picked
}

/// A compact description of a sorted set of 0-based agents as 1-based numbers:
/// `1–12`, `1, 5, 9` or `1, 5, …, 9973 (12 of 10000)`.
pub fn describe(agents: &[usize], total: usize) -> String {
    if agents.is_empty() {
        return "none".into();
    }
    let contiguous = agents.windows(2).all(|w| w[1] == w[0] + 1);
    let body = if contiguous && agents.len() > 2 {
        format!("{}–{}", agents[0] + 1, agents[agents.len() - 1] + 1)
    } else if agents.len() <= 8 {
        agents
            .iter()
            .map(|a| (a + 1).to_string())
            .collect::<Vec<_>>()
            .join(", ")
    } else {
        format!(
            "{}, {}, {}, …, {}",
            agents[0] + 1,
            agents[1] + 1,
            agents[2] + 1,
            agents[agents.len() - 1] + 1
        )
    };
    if agents.len() < total {
        format!("{body} ({} of {total})", agents.len())
    } else {
        body
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_when_few() {
        let r = vec![vec![0.0, 0.0]; 3];
        assert_eq!(spread_agents(&r, 12), vec![0, 1, 2]);
    }

    #[test]
    fn circle_is_covered() {
        // 100 agents on a circle: 4 picks are about a quarter turn apart.
        let r: Vec<Vec<f64>> = (0..100)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / 100.0;
                vec![a.cos(), a.sin()]
            })
            .collect();
        let p = spread_agents(&r, 4);
        assert_eq!(p.len(), 4);
        assert_eq!(p[0], 0);
        for w in p.windows(2) {
            assert!((20..=30).contains(&(w[1] - w[0])), "{p:?}");
        }
    }

    #[test]
    fn coincident_references_fall_back_to_numbers() {
        let r = vec![vec![1.0, 1.0]; 100];
        let p = spread_agents(&r, 5);
        assert_eq!(p.len(), 5);
        let mut q = p.clone();
        q.dedup();
        assert_eq!(q.len(), 5);
        assert!(p[4] > 50, "{p:?}");
    }

    #[test]
    fn descriptions() {
        assert_eq!(describe(&[0, 1, 2], 3), "1–3");
        assert_eq!(describe(&[0, 4, 8], 20), "1, 5, 9 (3 of 20)");
        let many: Vec<usize> = (0..12).map(|i| i * 10).collect();
        assert_eq!(describe(&many, 200), "1, 11, 21, …, 111 (12 of 200)");
    }
}
