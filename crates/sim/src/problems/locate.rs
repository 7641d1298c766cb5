//! Where a field path such as `scenarios[1].events[0].kick.t` stands in the
//! YAML text, for error messages that name the line and column.

/// Best-effort line and column of a field path such as `scenarios[1].events[0].kick.t`
/// in block- or flow-style YAML. Falls back to the nearest ancestor that can be found.
pub fn locate(text: &str, path: &str) -> Option<(usize, usize)> {
    if path.is_empty() {
        return None;
    }
    let lines: Vec<&str> = text.lines().collect();
    // Current search window: [lo, hi) lines, with the parent's indentation.
    let (mut lo, mut hi) = (0usize, lines.len());
    let mut parent_indent: isize = -1;
    let mut found: Option<(usize, usize)> = None;
    for segment in path.split('.') {
        let (key, indices) = split_indices(segment);
        // Find `key:` in the window, deeper than the parent.
        let mut hit = None;
        for (n, line) in lines.iter().enumerate().take(hi).skip(lo) {
            let indent = line.len() - line.trim_start().len();
            let trimmed = line.trim_start().trim_start_matches("- ");
            if (indent as isize) <= parent_indent
                && n > lo
                && !line.trim().is_empty()
                && !line.trim_start().starts_with('#')
            {
                break;
            }
            if let Some(col) = find_key(line, key)
                && (trimmed.starts_with(key)
                    || line[..col].contains('{')
                    || line[..col].trim_end().ends_with(',')
                    || line[..col].trim_end().ends_with('-'))
            {
                hit = Some((n, col, indent));
                break;
            }
        }
        let Some((n, col, indent)) = hit else {
            return found;
        };
        found = Some((n + 1, col + 1));
        lo = n;
        parent_indent = indent as isize;
        hi = block_end(&lines, n, indent);
        // Descend into list items: only the list's own items count, those at the
        // indentation of its first item (not the items of lists nested in them).
        for idx in indices {
            let mut count = 0usize;
            let mut item = None;
            let mut item_indent: Option<usize> = None;
            for (m, line) in lines.iter().enumerate().take(hi).skip(lo + 1) {
                if line.trim_start().starts_with("- ") || line.trim() == "-" {
                    let ind = line.len() - line.trim_start().len();
                    if *item_indent.get_or_insert(ind) != ind {
                        continue;
                    }
                    if count == idx {
                        item = Some(m);
                        break;
                    }
                    count += 1;
                }
            }
            let Some(m) = item else { return found };
            let ind = lines[m].len() - lines[m].trim_start().len();
            found = Some((m + 1, ind + 1));
            lo = m;
            hi = item_end(&lines, m, ind);
            parent_indent = ind as isize - 1;
        }
    }
    found
}

fn split_indices(segment: &str) -> (&str, Vec<usize>) {
    let key_end = segment.find('[').unwrap_or(segment.len());
    let idx = segment[key_end..]
        .split(['[', ']'])
        .filter(|s| !s.is_empty())
        .filter_map(|s| s.parse().ok())
        .collect();
    (&segment[..key_end], idx)
}

fn find_key(line: &str, key: &str) -> Option<usize> {
    let pat = format!("{key}:");
    let mut start = 0;
    while let Some(i) = line[start..].find(&pat) {
        let at = start + i;
        let before = line[..at].chars().last();
        if before.is_none_or(|c| !(c.is_alphanumeric() || c == '_')) {
            return Some(at);
        }
        start = at + pat.len();
    }
    None
}

fn block_end(lines: &[&str], n: usize, indent: usize) -> usize {
    for (m, line) in lines.iter().enumerate().skip(n + 1) {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let ind = line.len() - line.trim_start().len();
        // A list may sit at the same indentation as its key.
        if ind < indent || (ind == indent && !line.trim_start().starts_with('-')) {
            return m;
        }
    }
    lines.len()
}

fn item_end(lines: &[&str], m: usize, indent: usize) -> usize {
    for (k, line) in lines.iter().enumerate().skip(m + 1) {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let ind = line.len() - line.trim_start().len();
        if ind <= indent {
            return k;
        }
    }
    lines.len()
}

#[cfg(test)]
mod tests {
    use super::locate;

    const BLOCK: &str = "description: x\nrates:\n  filter_hz: 50\n  sensor_hz: 7\nscenarios:\n  - name: a\n    events:\n      - kick: { t: 12.0, delta_omega: 2.2 }\n  - name: b\n";

    #[test]
    fn finds_nested_keys_and_list_items_in_block_style() {
        assert_eq!(locate(BLOCK, "rates.sensor_hz"), Some((4, 3)));
        assert_eq!(locate(BLOCK, "scenarios[1].name"), Some((9, 5)));
        // A key inside a flow mapping on a list item's line.
        assert_eq!(
            locate(BLOCK, "scenarios[0].events[0].kick.t"),
            Some((8, 17))
        );
    }

    #[test]
    fn flow_style_lists_and_maps() {
        let text = "description: x\nestimators: [ekf-analytic, { name: ukf, alpha: 0.5 }]\nplant: { length: -1.0, mass: 2 }\n";
        assert_eq!(locate(text, "plant.mass"), Some((3, 24)));
        assert_eq!(locate(text, "plant.length"), Some((3, 10)));
        // A list written in flow style: the item cannot be told apart, the line can.
        assert_eq!(locate(text, "estimators[1].alpha").map(|p| p.0), Some(2));
    }

    #[test]
    fn commented_out_lines_are_not_matches() {
        let text = "description: x\n# rates:\n#   sensor_hz: 5\nrates:\n  sensor_hz: 7\n";
        assert_eq!(locate(text, "rates.sensor_hz"), Some((5, 3)));
    }

    #[test]
    fn a_missing_path_falls_back_to_its_nearest_ancestor() {
        assert_eq!(locate(BLOCK, "rates.nothing"), Some((2, 1)));
        assert_eq!(locate(BLOCK, "nowhere"), None);
        assert_eq!(locate(BLOCK, ""), None);
    }
}
