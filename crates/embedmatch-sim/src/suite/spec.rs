//! The suite file: a list of domains and the evaluation settings they share.
//!
//! ```json
//! { "format": "embedmatch-suite", "version": 1,
//!   "defaults": { "frames": 60, "wrong_prior_share": 0.25, "refine_scale": 0.05 },
//!   "domains": [
//!     { "name": "scene 1, summer map, autumn frames",
//!       "field": "fields/s1-summer", "drone_raster": "scenes/s1/autumn.tif" },
//!     { "name": "tiles, another camera", "field": "fields/wildnav",
//!       "drone_raster": ["tiles/a.png", "tiles/b.png"], "crs": "EPSG:4326",
//!       "appearance": { "kind": "radiometric", "strength": 1.0 } } ] }
//! ```
//!
//! Paths are relative to the suite file's folder. A domain's settings override
//! the defaults, which override `eval`'s.

use super::resolve;
use crate::appearance::Appearance;
use crate::eval::EvalSpec;
use crate::world::{CameraSpec, RunError, WorldSpec};
use embedmatch_core::align::Method;
use serde::Deserialize;
use std::path::{Path, PathBuf};

pub const FORMAT_NAME: &str = "embedmatch-suite";
pub const FORMAT_VERSION: u32 = 1;
/// Most domains a suite may list.
pub const MAX_DOMAINS: usize = 256;
/// Largest suite file read, bytes.
pub const MAX_SUITE_BYTES: u64 = 1 << 20;

/// Evaluation settings a domain may set; an absent one is inherited.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainSettings {
    pub frames: Option<usize>,
    pub wrong_prior_share: Option<f64>,
    pub seed: Option<u64>,
    /// Prior error up to this share of the frame's ground width.
    pub prior_frac: Option<f64>,
    /// Prior error up to this many metres (overrides `prior_frac`): the same
    /// priors at every flight height.
    pub prior_max_m: Option<f64>,
    pub emax_m: Option<f64>,
    pub tilt_deg: Option<f64>,
    pub min_tilt_deg: Option<f64>,
    pub altitude_error: Option<f64>,
    pub altitude_m: Option<f64>,
    pub hfov_deg: Option<f64>,
    pub frame_px: Option<u32>,
    pub photometric: Option<f64>,
    pub appearance: Option<Appearance>,
    pub refine_scale: Option<f64>,
    pub refine_heading: Option<f64>,
    pub method: Option<Method>,
    /// An acceptance rule file for the runs (the table's "built-in" columns).
    pub accept_rule: Option<PathBuf>,
    /// The satellite raster(s) the field was prepared from: the map the
    /// baselines search (`eval-suite --baselines`); a domain without it has no
    /// baseline rows.
    pub map_raster: Option<Vec<PathBuf>>,
}

impl DomainSettings {
    /// `self` where set, else `base`.
    fn over(&self, base: &DomainSettings) -> DomainSettings {
        macro_rules! pick {
            ($($f:ident),*) => { DomainSettings { $($f: self.$f.clone().or_else(|| base.$f.clone())),* } };
        }
        pick!(
            frames,
            wrong_prior_share,
            seed,
            prior_frac,
            prior_max_m,
            emax_m,
            tilt_deg,
            min_tilt_deg,
            altitude_error,
            altitude_m,
            hfov_deg,
            frame_px,
            photometric,
            appearance,
            refine_scale,
            refine_heading,
            method,
            accept_rule,
            map_raster
        )
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSuite {
    format: String,
    version: u32,
    #[serde(default)]
    defaults: DomainSettings,
    domains: Vec<RawDomain>,
}

#[derive(Clone, Debug, Deserialize)]
struct RawDomain {
    name: String,
    field: PathBuf,
    drone_raster: OneOrMany,
    #[serde(default)]
    crs: Option<String>,
    #[serde(flatten)]
    settings: serde_json::Map<String, serde_json::Value>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(PathBuf),
    Many(Vec<PathBuf>),
}

/// One domain, its paths resolved and its settings merged.
#[derive(Clone, Debug, PartialEq)]
pub struct DomainSpec {
    pub name: String,
    /// The output folder's name: the name in lower-case letters, digits and '-'.
    pub slug: String,
    pub field: PathBuf,
    pub drone_raster: Vec<PathBuf>,
    pub crs: Option<String>,
    pub settings: DomainSettings,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SuiteSpec {
    pub path: PathBuf,
    pub domains: Vec<DomainSpec>,
    /// Run the baselines beside every domain that names its `map_raster`
    /// (not part of the file: `eval-suite --baselines`).
    pub baselines: Option<crate::eval::Baselines>,
}

impl SuiteSpec {
    /// Reads and checks a suite file: its format, every domain's name (unique),
    /// paths and settings (a setting this build does not know is an error, not a
    /// silent default).
    pub fn read(path: &Path) -> Result<SuiteSpec, RunError> {
        let bad = |what: String| RunError::Inputs(format!("{}: {what}", path.display()));
        let meta = std::fs::metadata(path)
            .map_err(|e| RunError::step(format!("suite file {}", path.display()), e))?;
        if !meta.is_file() {
            return Err(bad("not a regular file".into()));
        }
        if meta.len() > MAX_SUITE_BYTES {
            return Err(bad(format!(
                "{} bytes, more than the {MAX_SUITE_BYTES} a suite file may have",
                meta.len()
            )));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| RunError::step(format!("reading {}", path.display()), e))?;
        let raw: RawSuite =
            serde_json::from_str(&text).map_err(|e| bad(format!("not a suite file: {e}")))?;
        if raw.format != FORMAT_NAME {
            return Err(bad(format!(
                "format {:?}, expected {FORMAT_NAME:?}",
                raw.format
            )));
        }
        if raw.version == 0 || raw.version > FORMAT_VERSION {
            return Err(bad(format!(
                "version {} (this build reads {FORMAT_VERSION})",
                raw.version
            )));
        }
        if raw.domains.is_empty() || raw.domains.len() > MAX_DOMAINS {
            return Err(bad(format!(
                "{} domains (1–{MAX_DOMAINS} allowed)",
                raw.domains.len()
            )));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let mut domains: Vec<DomainSpec> = Vec::new();
        for d in raw.domains {
            let settings: DomainSettings =
                serde_json::from_value(serde_json::Value::Object(d.settings))
                    .map_err(|e| bad(format!("domain {:?}: {e}", d.name)))?;
            let slug = slug(&d.name);
            if d.name.trim().is_empty() {
                return Err(bad("a domain has an empty name".into()));
            }
            if domains.iter().any(|o| o.slug == slug) {
                return Err(bad(format!(
                    "domain {:?}: another domain has the same name (folder {slug})",
                    d.name
                )));
            }
            let rasters = match d.drone_raster {
                OneOrMany::One(p) => vec![p],
                OneOrMany::Many(v) => v,
            };
            if rasters.is_empty() {
                return Err(bad(format!("domain {:?}: drone_raster is empty", d.name)));
            }
            let mut settings = settings.over(&raw.defaults);
            settings.accept_rule = settings.accept_rule.map(|p| resolve(base, &p));
            settings.map_raster = settings
                .map_raster
                .map(|v| v.iter().map(|p| resolve(base, p)).collect());
            domains.push(DomainSpec {
                name: d.name,
                slug,
                field: resolve(base, &d.field),
                drone_raster: rasters.iter().map(|p| resolve(base, p)).collect(),
                crs: d.crs,
                settings,
            });
        }
        Ok(SuiteSpec {
            path: path.to_path_buf(),
            domains,
            baselines: None,
        })
    }
}

fn slug(name: &str) -> String {
    let mut s = String::new();
    for c in name.chars().flat_map(char::to_lowercase) {
        if c.is_ascii_alphanumeric() {
            s.push(c);
        } else if !s.ends_with('-') {
            s.push('-');
        }
    }
    s.trim_matches('-').chars().take(80).collect()
}

impl DomainSpec {
    /// The evaluation of this domain into `out`: one method (search unless set).
    pub fn eval_spec(&self, out: PathBuf) -> EvalSpec {
        let s = &self.settings;
        let world = WorldSpec {
            field: self.field.clone(),
            drone_raster: self.drone_raster.clone(),
            crs: self.crs.clone(),
            accept_rule: s.accept_rule.clone(),
            ..WorldSpec::default()
        };
        let d = CameraSpec::default();
        let camera = CameraSpec {
            altitude_m: s.altitude_m.unwrap_or(d.altitude_m),
            hfov_deg: s.hfov_deg.unwrap_or(d.hfov_deg),
            frame_px: s.frame_px.unwrap_or(d.frame_px),
        };
        let mut e = EvalSpec::new(world, out);
        let width = camera.frame_width_m();
        e.camera = camera;
        e.methods = vec![s.method.unwrap_or(Method::Search)];
        e.frames = s.frames.unwrap_or(e.frames);
        e.wrong_prior_share = s.wrong_prior_share.unwrap_or(e.wrong_prior_share);
        e.seed = s.seed.unwrap_or(e.seed);
        e.prior_frac = match s.prior_max_m {
            Some(m) if width > 0.0 => m / width,
            _ => s.prior_frac.unwrap_or(e.prior_frac),
        };
        e.emax_m = s.emax_m.unwrap_or(e.emax_m);
        e.tilt_deg = s.tilt_deg.unwrap_or(e.tilt_deg);
        e.min_tilt_deg = s.min_tilt_deg.unwrap_or(e.min_tilt_deg);
        e.altitude_error = s.altitude_error.unwrap_or(e.altitude_error);
        e.photometric = s.photometric.unwrap_or(e.photometric);
        e.appearance = s.appearance.unwrap_or(e.appearance);
        e.refine_scale = s.refine_scale.or(e.refine_scale);
        e.refine_heading = s.refine_heading.or(e.refine_heading);
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domains_inherit_defaults_and_unknown_settings_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("suite.json");
        std::fs::write(
            &p,
            r#"{"format":"embedmatch-suite","version":1,
                "defaults":{"frames":12,"refine_scale":0.05},
                "domains":[{"name":"A b","field":"f","drone_raster":"r.tif","frames":5,
                            "appearance":{"kind":"season","strength":0.5},
                            "map_raster":["m.tif","/abs/n.tif"]},
                           {"name":"c","field":"/abs/f","drone_raster":["x","y"],"prior_max_m":19,"altitude_m":200}]}"#,
        )
        .unwrap();
        let s = SuiteSpec::read(&p).unwrap();
        assert_eq!(s.domains[0].slug, "a-b");
        assert_eq!(s.domains[0].field, dir.path().join("f"));
        let e0 = s.domains[0].eval_spec(dir.path().join("o"));
        assert_eq!((e0.frames, e0.refine_scale), (5, Some(0.05)));
        assert_eq!(e0.appearance, Appearance::Season { strength: 0.5 });
        let e1 = s.domains[1].eval_spec(dir.path().join("o"));
        assert_eq!(e1.frames, 12);
        assert!((e1.prior_frac * e1.camera.frame_width_m() - 19.0).abs() < 1e-9);
        assert_eq!(s.domains[1].drone_raster.len(), 2);
        // The map the baselines search, resolved like the other paths; absent: none.
        assert_eq!(
            s.domains[0].settings.map_raster,
            Some(vec![dir.path().join("m.tif"), PathBuf::from("/abs/n.tif")])
        );
        assert_eq!(s.domains[1].settings.map_raster, None);

        std::fs::write(
            &p,
            r#"{"format":"embedmatch-suite","version":1,
                "domains":[{"name":"a","field":"f","drone_raster":"r","framez":5}]}"#,
        )
        .unwrap();
        let e = SuiteSpec::read(&p).unwrap_err().to_string();
        assert!(e.contains("framez") && e.contains("domain \"a\""), "{e}");
        std::fs::write(&p, r#"{"format":"x","version":1,"domains":[]}"#).unwrap();
        let e = SuiteSpec::read(&p).unwrap_err().to_string();
        assert!(e.contains("format \"x\""), "{e}");
    }
}
