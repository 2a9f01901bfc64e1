//! Baselines: the run a regression rule compares against. A night's baseline is the latest
//! complete earlier night of the same campaign file and sample count; `gate --baseline`
//! checks the run it is given the same way.

use std::path::{Path, PathBuf};

use super::manifest::Manifest;
use super::short;
use super::status::open_complete;

/// What makes two runs comparable: the campaign, the SHA-256 of its file and its samples.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Identity {
    pub campaign: String,
    pub sha256: String,
    pub samples: usize,
}

impl Identity {
    pub fn of(m: &Manifest) -> Self {
        Identity {
            campaign: m.campaign.clone(),
            sha256: m.campaign_sha256.clone(),
            samples: m.samples,
        }
    }

    /// How `other` differs from this run, in words; empty when it does not.
    pub fn differences(&self, other: &Identity) -> Vec<String> {
        let mut out = Vec::new();
        if other.campaign != self.campaign {
            out.push(format!(
                "it is a run of campaign {}, not {}",
                other.campaign, self.campaign
            ));
        }
        if other.sha256 != self.sha256 {
            out.push(format!(
                "its campaign file differs (SHA-256 {} against {})",
                short(&other.sha256),
                short(&self.sha256)
            ));
        }
        if other.samples != self.samples {
            out.push(format!(
                "it flew {} scenarios, not {}",
                other.samples, self.samples
            ));
        }
        out
    }
}

/// A night chosen as baseline, and what differs from tonight when it is not a like one.
#[derive(Clone, Debug, PartialEq)]
pub struct Chosen {
    pub dir: PathBuf,
    pub differences: Vec<String>,
}

/// The baseline of the night `date` (YYYY-MM-DD) of the campaign `tonight` under `root`
/// (`<results>/<campaign>`): among the complete runs in directories named by an earlier date
/// (`YYYY-MM-DD`, or `YYYY-MM-DD-K` for a later run that night), the latest whose campaign
/// file and sample count match; failing that, the latest of the campaign, with what differs.
/// Manual runs (other names) and later nights are never baselines.
pub fn previous_night(root: &Path, date: &str, tonight: &Identity) -> Option<Chosen> {
    let entries = std::fs::read_dir(root).ok()?;
    let mut nights: Vec<((String, u32), PathBuf, Identity)> = entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let key = night_of(&name).filter(|(d, _)| d.as_str() < date)?;
            let (manifest, _) = open_complete(&e.path()).ok()?;
            Some((key, e.path(), Identity::of(&manifest)))
        })
        .filter(|(_, _, id)| id.campaign == tonight.campaign)
        .collect();
    nights.sort_by(|a, b| a.0.cmp(&b.0));
    let like = nights
        .iter()
        .rev()
        .find(|(_, _, id)| tonight.differences(id).is_empty());
    let (_, dir, id) = like.or(nights.last())?;
    Some(Chosen {
        dir: dir.clone(),
        differences: tonight.differences(id),
    })
}

/// The date and run number of a night's directory name: `2026-12-14` is (that date, 1),
/// `2026-12-14-2` its second run.
fn night_of(name: &str) -> Option<(String, u32)> {
    let (date, k) = match name.get(10..) {
        Some("") => (name, 1),
        Some(rest) => (&name[..10], rest.strip_prefix('-')?.parse().ok()?),
        None => return None,
    };
    date.parse::<jiff::civil::Date>().ok()?;
    Some((date.to_string(), k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nights_are_dates_with_an_optional_run_number() {
        assert_eq!(night_of("2026-12-14"), Some(("2026-12-14".into(), 1)));
        assert_eq!(night_of("2026-12-14-3"), Some(("2026-12-14".into(), 3)));
        assert_eq!(night_of("tiny"), None);
        assert_eq!(night_of("2026-12-14x"), None);
        assert_eq!(night_of("2026-13-14"), None);
        assert_eq!(night_of("20261214T101010Z"), None);
    }

    #[test]
    fn differences_name_the_campaign_its_file_and_samples() {
        let a = Identity {
            campaign: "smoke".into(),
            sha256: "a".repeat(64),
            samples: 50,
        };
        assert!(a.differences(&a).is_empty());
        let b = Identity {
            campaign: "other".into(),
            sha256: "b".repeat(64),
            samples: 3,
        };
        let d = a.differences(&b).join("; ");
        assert!(d.contains("campaign other"), "{d}");
        assert!(d.contains("bbbbbbbbbbbb against aaaaaaaaaaaa"), "{d}");
        assert!(d.contains("3 scenarios, not 50"), "{d}");
    }
}
