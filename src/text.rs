//! Wording and markup shared by messages and documents: a count with its noun, singular for
//! one; text escaped for XML and HTML and for a terminal; names safe to become paths.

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

/// Text for XML and HTML, attributes and content (control characters, not allowed in XML
/// 1.0, become spaces).
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // Control characters are not allowed in XML 1.0.
            c if (c as u32) < 0x20 && !matches!(c, '\n' | '\t' | '\r') => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// The longest name of a campaign or controller.
pub const NAME_MAX: usize = 64;

/// Why `name` cannot name a campaign or a controller, which become directory and file names:
/// it needs 1 to [`NAME_MAX`] letters, digits, '-', '_' or '.', and must not start with '.'
/// (so neither `.` nor `..`, nor a hidden file).
pub fn path_name_problem(name: &str) -> Option<String> {
    let allowed = |ch: char| ch.is_ascii_alphanumeric() || "-_.".contains(ch);
    if name.is_empty() {
        Some("is empty".into())
    } else if name.len() > NAME_MAX {
        Some(format!(
            "is {} characters long, more than {NAME_MAX}",
            name.len()
        ))
    } else if name.starts_with('.') {
        Some("starts with '.' (a hidden file, or . or ..)".into())
    } else {
        let bad = name.chars().find(|ch| !allowed(*ch));
        bad.map(|ch| format!("holds {:?}", printable(&ch.to_string())))
    }
}

/// Text for a terminal: control characters (an ESC, a newline) written as escapes, so that a
/// name read from a file cannot move the cursor or forge a line.
pub fn printable(s: &str) -> std::borrow::Cow<'_, str> {
    if !s.chars().any(char::is_control) {
        return s.into();
    }
    s.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect::<String>()
        .into()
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

    #[test]
    fn path_names_are_plain_and_short() {
        for good in ["smoke", "ocm-cov", "ocm-cov-beta0.5", "a_b.c"] {
            assert_eq!(path_name_problem(good), None, "{good}");
        }
        for bad in [
            "",
            ".",
            "..",
            ".hidden",
            "a/b",
            "a\\b",
            "a b",
            "a\u{1b}[2J",
            "é",
        ] {
            assert!(path_name_problem(bad).is_some(), "{bad:?}");
        }
        assert!(path_name_problem(&"a".repeat(NAME_MAX)).is_none());
        assert!(path_name_problem(&"a".repeat(NAME_MAX + 1)).is_some());
    }

    #[test]
    fn control_characters_print_as_escapes() {
        assert_eq!(printable("ocm-cov"), "ocm-cov");
        assert_eq!(printable("a\u{1b}[2Jb\nc"), "a\\u{1b}[2Jb\\nc");
    }
}
