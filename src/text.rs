//! Wording shared by messages: a count with its noun, singular for one.

/// `n` and `noun`, plural unless `n` is 1: "1 run", "0 runs", "3 entries".
///
/// ```
/// use adaptmc::text::count;
/// assert_eq!(count(1, "scenario"), "1 scenario");
/// assert_eq!(count(2, "entry"), "2 entries");
/// ```
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        return format!("1 {noun}");
    }
    // A consonant before a final y: entry, entries (but day, days).
    let plural = match noun.strip_suffix('y') {
        Some(stem) if !stem.ends_with(['a', 'e', 'i', 'o', 'u']) => format!("{stem}ies"),
        _ => format!("{noun}s"),
    };
    format!("{n} {plural}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_is_singular_and_every_other_count_plural() {
        assert_eq!(count(1, "run"), "1 run");
        assert_eq!(count(0, "run"), "0 runs");
        assert_eq!(count(6000, "run"), "6000 runs");
        assert_eq!(count(1, "entry"), "1 entry");
        assert_eq!(count(3, "entry"), "3 entries");
        assert_eq!(count(2, "key"), "2 keys");
    }
}
