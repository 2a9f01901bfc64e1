//! JUnit XML for CI servers: a test suite per campaign run, a test case per (rule, controller).
//! FAIL and INCONCLUSIVE are failures (with their numbers), ERROR is an error (a campaign that
//! did not load or run), SKIP is skipped.
//!
//! The document conforms to the JUnit schema of Jenkins' xUnit plugin, the one Jenkins checks
//! reports against (`scripts/junit/junit-10.xsd`; `scripts/check-junit.sh` validates real
//! output with it). That schema allows `skipped` on a `testsuite` but not on `testsuites`, so
//! skips are counted per suite only.

use std::fmt::Write;

use super::{Status, Verdict};
use crate::text::escape;

/// The verdicts of one campaign run.
#[derive(Clone, Debug, PartialEq)]
pub struct Suite {
    pub campaign: String,
    /// The suite's name, like `smoke 2026-12-14`.
    pub name: String,
    pub verdicts: Vec<Verdict>,
}

/// A JUnit document with one test suite per [`Suite`].
pub fn junit_xml(suites: &[Suite]) -> String {
    let count = |vs: &[Verdict], s: &[Status]| vs.iter().filter(|v| s.contains(&v.status)).count();
    let all: Vec<Verdict> = suites.iter().flat_map(|s| s.verdicts.clone()).collect();
    let mut xml = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        xml,
        "<testsuites name=\"adaptmc gate\" tests=\"{}\" failures=\"{}\" errors=\"{}\">",
        all.len(),
        count(&all, &[Status::Fail, Status::Inconclusive]),
        count(&all, &[Status::Error]),
    );
    for Suite {
        campaign,
        name,
        verdicts,
    } in suites
    {
        let _ = writeln!(
            xml,
            "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{}\" errors=\"{}\" skipped=\"{}\">",
            escape(name),
            verdicts.len(),
            count(verdicts, &[Status::Fail, Status::Inconclusive]),
            count(verdicts, &[Status::Error]),
            count(verdicts, &[Status::Skip])
        );
        for v in verdicts {
            let case = format!("rule {} [{}] {}", v.rule, v.controller, v.label);
            let _ = write!(
                xml,
                "    <testcase classname=\"adaptmc.gate.{}\" name=\"{}\" time=\"0\"",
                escape(campaign),
                escape(&case)
            );
            let message = format!("{}: {}", v.status, v.detail);
            match v.status {
                Status::Pass => {
                    let _ = writeln!(
                        xml,
                        ">\n      <system-out>{}</system-out>\n    </testcase>",
                        escape(&message)
                    );
                }
                Status::Skip => {
                    let _ = writeln!(
                        xml,
                        ">\n      <skipped message=\"{}\"/>\n    </testcase>",
                        escape(&message)
                    );
                }
                Status::Error => {
                    let _ = writeln!(
                        xml,
                        ">\n      <error type=\"ERROR\" message=\"{}\">{}</error>\n    </testcase>",
                        escape(&message),
                        escape(&message)
                    );
                }
                Status::Fail | Status::Inconclusive => {
                    let _ = writeln!(
                        xml,
                        ">\n      <failure type=\"{}\" message=\"{}\">{}</failure>\n    </testcase>",
                        v.status,
                        escape(&message),
                        escape(&message)
                    );
                }
            }
        }
        xml.push_str("  </testsuite>\n");
    }
    xml.push_str("</testsuites>\n");
    xml
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_in_names_and_messages() {
        assert_eq!(escape("a <= b & \"c\""), "a &lt;= b &amp; &quot;c&quot;");
        let v = Verdict {
            rule: 1,
            label: "failure_rate <= 0.01".into(),
            controller: "ocm<cov>".into(),
            status: Status::Fail,
            value: Some(0.5),
            limit: Some(0.01),
            ..Verdict::error("smoke", "5 & 10".into())
        };
        let xml = junit_xml(&[Suite {
            campaign: "smoke".into(),
            name: "smoke 2026-12-14".into(),
            verdicts: vec![v],
        }]);
        assert!(xml.contains("ocm&lt;cov&gt;") && xml.contains("5 &amp; 10"));
        assert!(!xml.contains("<= 0.01"));
    }

    #[test]
    fn skips_are_counted_per_suite_not_on_testsuites() {
        // Jenkins' JUnit schema rejects a `skipped` attribute on `testsuites`.
        let v = Verdict {
            label: "no regression".into(),
            controller: "ocm".into(),
            status: Status::Skip,
            ..Verdict::error("smoke", "no baseline".into())
        };
        let xml = junit_xml(&[Suite {
            campaign: "smoke".into(),
            name: "smoke 2026-12-14".into(),
            verdicts: vec![v],
        }]);
        let doc = roxmltree::Document::parse(&xml).unwrap();
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "testsuites");
        assert_eq!(root.attribute("skipped"), None);
        let suite = root.first_element_child().unwrap();
        assert_eq!(suite.attribute("skipped"), Some("1"));
        assert_eq!(suite.attribute("tests"), Some("1"));
    }
}
