//! Acceptance rules measured outside this build: a JSON file that
//! `tools/calibrate_rule.py --write-rule` writes and `--accept-rule` reads.
//!
//! The built-in rules ([`super::calibration`]) cover the embedders and windows
//! measured here. Anything else — CLIP with real weights, another window, a
//! region whose imagery differs from the procedural scenes — starts on the
//! synthetic margin/z defaults, which mean little for it. A rule file lets a user
//! calibrate on their own evaluation runs and fly with the result, and it names
//! the embedder and window it was measured with, so it is never applied to a
//! field whose MEA surfaces it says nothing about.

use embedmatch_core::align::AcceptRule;
use embedmatch_embed::EmbedderIdentity;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const FORMAT_NAME: &str = "embedmatch-accept-rule";
pub const FORMAT_VERSION: u32 = 1;
/// Window sizes closer than this are the same window.
const WINDOW_TOLERANCE_M: f64 = 1e-6;

#[derive(Debug, thiserror::Error)]
pub enum RuleFileError {
    #[error("{}: cannot read: {error}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        error: std::io::Error,
    },
    #[error("{}: not an acceptance rule file: {what}", path.display())]
    Format { path: PathBuf, what: String },
    #[error("{}: not an acceptance rule file: not JSON ({source})", path.display())]
    NotJson {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{}: not an acceptance rule file: {source}", path.display())]
    Schema {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{}: {what}", path.display())]
    Invalid { path: PathBuf, what: String },
    #[error(
        "{}: measured for {rule_embedder} with {rule_window_m} m windows, but the field is {field_embedder} with {field_window_m} m windows",
        path.display()
    )]
    WrongField {
        path: PathBuf,
        rule_embedder: String,
        rule_window_m: f64,
        field_embedder: String,
        field_window_m: f64,
    },
    #[error("{}: holds no {which} rule", path.display())]
    Missing { path: PathBuf, which: &'static str },
}

/// The bars of one rule; an absent bar is no bar.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuleBars {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_margin: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_z: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_votes: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_peak: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_prominence: Option<f64>,
}

impl RuleBars {
    /// The bars of an acceptance rule; a margin or z bar at 0 or below is none
    /// (a fix at the surface maximum never has a negative one).
    pub fn of_rule(r: &AcceptRule) -> RuleBars {
        let positive = |v: f64| (v > 0.0).then_some(v);
        RuleBars {
            min_margin: positive(r.min_margin),
            min_z: positive(r.min_z),
            min_votes: r.min_votes,
            min_peak: r.min_peak,
            min_prominence: r.min_prominence,
        }
    }

    pub fn to_rule(self) -> AcceptRule {
        AcceptRule {
            // Margin and z of a fix at the surface maximum are never negative.
            min_margin: self.min_margin.unwrap_or(0.0),
            min_z: self.min_z.unwrap_or(0.0),
            min_votes: self.min_votes,
            min_peak: self.min_peak,
            min_prominence: self.min_prominence,
        }
    }

    /// Each bar within the range its measure can take.
    fn check(&self) -> Result<(), String> {
        let bars = [
            ("min_margin", self.min_margin, -2.0, 2.0),
            ("min_z", self.min_z, 0.0, 1e3),
            ("min_votes", self.min_votes, 0.0, 1.0),
            ("min_peak", self.min_peak, -1.0, 1.0),
            ("min_prominence", self.min_prominence, 0.0, 1.0),
        ];
        for (name, value, lo, hi) in bars {
            if let Some(v) = value {
                if !(v.is_finite() && (lo..=hi).contains(&v)) {
                    return Err(format!("{name} {v} is outside [{lo}, {hi}]"));
                }
            }
        }
        Ok(())
    }
}

/// The file: which field it applies to, the precision-first rule `align`
/// reports by, and optionally a recall-first one for a tracking loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuleFile {
    pub format: String,
    pub version: u32,
    /// Embedder name, as the field's identity records it.
    pub embedder: String,
    pub window_m: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub align: Option<RuleBars>,
    #[serde(default, rename = "loop", skip_serializing_if = "Option::is_none")]
    pub loop_rule: Option<RuleBars>,
    /// How it was measured (free text).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured: Option<String>,
}

/// Largest rule file read: a rule is a few hundred bytes of JSON with its
/// provenance; a megabyte is a mistake (or `/dev/zero`), not a rule.
pub const MAX_RULE_FILE_BYTES: u64 = 1 << 20;

/// A rule file read and checked, with the path it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedRuleFile {
    pub path: PathBuf,
    pub file: RuleFile,
}

impl LoadedRuleFile {
    pub fn read(path: &Path) -> Result<LoadedRuleFile, RuleFileError> {
        let text = embedmatch_core::fsutil::read_text_capped(path, MAX_RULE_FILE_BYTES).map_err(
            |error| RuleFileError::Read {
                path: path.to_path_buf(),
                error,
            },
        )?;
        let format = |what: String| RuleFileError::Format {
            path: path.to_path_buf(),
            what,
        };
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|source| RuleFileError::NotJson {
                path: path.to_path_buf(),
                source,
            })?;
        if value.get("format").and_then(|f| f.as_str()) != Some(FORMAT_NAME) {
            return Err(format(format!("no \"format\": \"{FORMAT_NAME}\"")));
        }
        let file: RuleFile =
            serde_json::from_value(value).map_err(|source| RuleFileError::Schema {
                path: path.to_path_buf(),
                source,
            })?;
        let invalid = |what: String| RuleFileError::Invalid {
            path: path.to_path_buf(),
            what,
        };
        if file.version == 0 || file.version > FORMAT_VERSION {
            return Err(invalid(format!(
                "format version {} (this build reads {FORMAT_VERSION})",
                file.version
            )));
        }
        if !(file.window_m.is_finite() && file.window_m > 0.0) {
            return Err(invalid(format!(
                "window_m {} is not a positive size",
                file.window_m
            )));
        }
        if file.align.is_none() && file.loop_rule.is_none() {
            return Err(invalid("holds neither an align nor a loop rule".into()));
        }
        for (which, bars) in [("align", &file.align), ("loop", &file.loop_rule)] {
            if let Some(b) = bars {
                b.check()
                    .map_err(|e| invalid(format!("{which} rule: {e}")))?;
            }
        }
        Ok(LoadedRuleFile {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Reads the file and checks it applies to a field of this embedder and window.
    pub fn for_field(
        path: &Path,
        identity: &EmbedderIdentity,
        window_m: f64,
    ) -> Result<LoadedRuleFile, RuleFileError> {
        let f = Self::read(path)?;
        f.check_field(identity, window_m)?;
        Ok(f)
    }

    /// Refuses a field made by another embedder or pooled over another window.
    pub fn check_field(
        &self,
        identity: &EmbedderIdentity,
        window_m: f64,
    ) -> Result<(), RuleFileError> {
        let f = &self.file;
        if f.embedder != identity.name || (f.window_m - window_m).abs() > WINDOW_TOLERANCE_M {
            return Err(RuleFileError::WrongField {
                path: self.path.clone(),
                rule_embedder: f.embedder.clone(),
                rule_window_m: f.window_m,
                field_embedder: identity.name.clone(),
                field_window_m: window_m,
            });
        }
        Ok(())
    }

    /// The rule `align` reports by.
    pub fn align_rule(&self) -> Result<AcceptRule, RuleFileError> {
        self.file
            .align
            .map(RuleBars::to_rule)
            .ok_or_else(|| RuleFileError::Missing {
                path: self.path.clone(),
                which: "align",
            })
    }

    /// The rule a tracking loop fuses by: the file's loop rule, else its align
    /// rule (stricter: fewer fixes, each more trustworthy).
    pub fn loop_rule(&self) -> AcceptRule {
        self.file
            .loop_rule
            .or(self.file.align)
            .map(RuleBars::to_rule)
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--accept-rule /dev/zero` was read until memory ran out.
    #[cfg(unix)]
    #[test]
    fn a_device_as_a_rule_file_is_refused_unread() {
        let e = LoadedRuleFile::read(Path::new("/dev/zero")).unwrap_err();
        assert!(
            e.to_string()
                .contains("not a regular file (a character device)"),
            "{e}"
        );
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn a_written_rule_reads_back_and_applies_to_its_field_only() {
        let dir = tempfile::tempdir().unwrap();
        let file = RuleFile {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            embedder: "clip-vit-b32".into(),
            window_m: 16.0,
            align: Some(RuleBars {
                min_votes: Some(0.4),
                min_peak: Some(0.8),
                ..Default::default()
            }),
            loop_rule: None,
            measured: Some("two eval runs".into()),
        };
        let p = write(
            dir.path(),
            "r.json",
            &serde_json::to_string_pretty(&file).unwrap(),
        );
        let loaded = LoadedRuleFile::read(&p).unwrap();
        assert_eq!(loaded.file, file);
        let rule = loaded.align_rule().unwrap();
        assert_eq!(rule.min_votes, Some(0.4));
        assert_eq!(rule.min_peak, Some(0.8));
        assert_eq!((rule.min_margin, rule.min_z), (0.0, 0.0));
        // Without a loop rule the loop fuses by the align rule.
        assert_eq!(loaded.loop_rule(), rule);
        loaded
            .check_field(&EmbedderIdentity::named("clip-vit-b32"), 16.0)
            .unwrap();
        for (name, w) in [("clip-vit-b32", 8.0), ("effnet-lite0", 16.0)] {
            let e = loaded
                .check_field(&EmbedderIdentity::named(name), w)
                .unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains("r.json") && msg.contains("but the field is"),
                "{msg}"
            );
        }
    }

    #[test]
    fn bad_rule_files_are_refused_with_one_line_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let head = r#""format": "embedmatch-accept-rule", "version": 1, "embedder": "e""#;
        let cases = [
            ("not-json", "{ votes".to_string(), "not JSON"),
            ("no-format", r#"{"align": {}}"#.to_string(), "format"),
            (
                "typo",
                format!(r#"{{{head}, "window_m": 8, "align": {{"min_vote": 0.4}}}}"#),
                "min_vote",
            ),
            (
                "votes-range",
                format!(r#"{{{head}, "window_m": 8, "align": {{"min_votes": 1.5}}}}"#),
                "min_votes 1.5",
            ),
            (
                "peak-range",
                format!(r#"{{{head}, "window_m": 8, "loop": {{"min_peak": -3}}}}"#),
                "loop rule: min_peak",
            ),
            (
                "window",
                format!(r#"{{{head}, "window_m": 0, "align": {{}}}}"#),
                "window_m 0",
            ),
            (
                "empty",
                format!(r#"{{{head}, "window_m": 8}}"#),
                "neither an align nor a loop rule",
            ),
            (
                "newer",
                r#"{"format": "embedmatch-accept-rule", "version": 9, "embedder": "e", "window_m": 8, "align": {}}"#
                    .to_string(),
                "format version 9",
            ),
        ];
        for (name, text, needle) in cases {
            let p = write(dir.path(), &format!("{name}.json"), &text);
            let msg = LoadedRuleFile::read(&p).unwrap_err().to_string();
            assert!(msg.contains(&format!("{name}.json")), "{name}: {msg}");
            assert!(msg.contains(needle), "{name}: {msg}");
            assert!(!msg.contains('\n'), "{name}: {msg}");
        }
        let missing = LoadedRuleFile::read(&dir.path().join("absent.json")).unwrap_err();
        assert!(missing.to_string().contains("cannot read"), "{missing}");
        let loop_only = write(
            dir.path(),
            "loop-only.json",
            &format!(r#"{{{head}, "window_m": 8, "loop": {{"min_z": 2}}}}"#),
        );
        let e = LoadedRuleFile::read(&loop_only)
            .unwrap()
            .align_rule()
            .unwrap_err();
        assert!(e.to_string().contains("no align rule"), "{e}");
    }
}
