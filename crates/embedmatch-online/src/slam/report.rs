//! What a simulated flight reports: per image point, the true, odometry-only and
//! Embed Match positions with their errors and the fix's numbers (CSV), and the
//! flight's summary (`summary.json` of `embedmatch fly`).

use super::metrics::TrajectoryErrors;
use super::tracker::{FixOutcome, ImagePoint};
use super::tum::{write_atomically, TrajectoryError};
use embedmatch_core::geom::Point;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// The flight's outcome, odometry alone against odometry + Embed Match.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlightSummary {
    pub frames: usize,
    pub distance_m: f64,
    pub vo_max_error_m: f64,
    pub vo_final_error_m: f64,
    pub vo_rmse_m: f64,
    pub vo_growth_m_per_km: f64,
    pub em_max_error_m: f64,
    pub em_final_error_m: f64,
    pub em_rmse_m: f64,
    pub em_growth_m_per_km: f64,
    pub accepted_fixes: usize,
    /// Of the accepted fixes, those taken on the agreement of recent fixes
    /// rather than on their frame's own confidence.
    pub accepted_by_sequence: usize,
    /// Of the accepted fixes, those taken on the mean of recent frames'
    /// surfaces rather than on their frame's own confidence.
    pub accepted_by_stack: usize,
    pub rejected_fixes: usize,
    pub failed_fixes: usize,
    /// Image points whose measured step was not used: LocalAlign failed or a
    /// gate refused it (the previous motion was reused), or a confident fix
    /// contradicted it.
    pub odometry_lost: usize,
    /// Accepted fixes farther than `wrong_fix_m` from the truth.
    pub wrong_accepted_fixes: usize,
    pub wrong_fix_m: f64,
}

/// Per-point errors of both chains, with the summary.
#[derive(Clone, Debug)]
pub struct FlightReport {
    pub vo: TrajectoryErrors,
    pub em: TrajectoryErrors,
    pub summary: FlightSummary,
}

impl FlightReport {
    /// `truth[i]` is the true position of `points[i]`; an accepted fix farther
    /// than `wrong_fix_m` from it counts as wrong.
    pub fn new(
        truth: &[Point],
        points: &[ImagePoint],
        wrong_fix_m: f64,
    ) -> Result<Self, TrajectoryError> {
        let vo_est: Vec<Point> = points.iter().map(|p| p.odometry_only).collect();
        let em_est: Vec<Point> = points.iter().map(|p| p.estimate).collect();
        let vo = TrajectoryErrors::new(truth, &vo_est)?;
        let em = TrajectoryErrors::new(truth, &em_est)?;
        let count = |f: fn(&FixOutcome) -> bool| points.iter().filter(|p| f(&p.fix)).count();
        let wrong = points
            .iter()
            .zip(truth)
            .filter(|(p, t)| {
                matches!(&p.fix, FixOutcome::Accepted(s) if s.position.distance(**t) > wrong_fix_m)
            })
            .count();
        let summary = FlightSummary {
            frames: points.len(),
            distance_m: vo.total_distance_m(),
            vo_max_error_m: vo.max_m,
            vo_final_error_m: vo.final_m,
            vo_rmse_m: vo.rmse_m,
            vo_growth_m_per_km: vo.growth_m_per_km(),
            em_max_error_m: em.max_m,
            em_final_error_m: em.final_m,
            em_rmse_m: em.rmse_m,
            em_growth_m_per_km: em.growth_m_per_km(),
            accepted_fixes: count(|f| matches!(f, FixOutcome::Accepted(_))),
            accepted_by_sequence: count(|f| matches!(f, FixOutcome::Accepted(s) if s.by_sequence)),
            accepted_by_stack: count(|f| matches!(f, FixOutcome::Accepted(s) if s.by_stack)),
            rejected_fixes: count(|f| matches!(f, FixOutcome::Rejected(_))),
            failed_fixes: count(|f| matches!(f, FixOutcome::Failed { .. })),
            odometry_lost: points.iter().filter(|p| p.odometry_lost.is_some()).count(),
            wrong_accepted_fixes: wrong,
            wrong_fix_m,
        };
        Ok(Self { vo, em, summary })
    }
}

/// Header of [`flight_csv`].
pub const FLIGHT_CSV_HEADER: &str = "index,distance_m,true_x,true_y,vo_x,vo_y,em_x,em_y,\
vo_error_m,em_error_m,status,score,margin,z,emax_m,error_radius_m,accepted,fix_x,fix_y,fix_error_m,\
sigma_m,confident,odometry_lost,votes,refused,stack_frames,stack_margin,stack_z,stack_x,stack_y,by_stack";

/// One line per image point (CSV with the header above). `confident`: the
/// frame's own rule accepted the fix (1/0, empty without a fix);
/// `odometry_lost`: why LocalAlign's step was not used (commas replaced), empty
/// where it was; `votes`: the share of windows that voted for the fix;
/// `refused`: why the frame's own rule refused it (reasons joined by `; `). A
/// fix that is confident and still rejected was too far from the prediction.
/// `stack_*`: the mean of the recent surfaces ([`super::stack`]): how many were
/// laid, its peak's margin, z and position; `by_stack`: accepted on it.
pub fn flight_csv(
    truth: &[Point],
    points: &[ImagePoint],
    report: &FlightReport,
) -> Result<String, TrajectoryError> {
    if truth.len() != points.len() || report.em.errors_m.len() != points.len() {
        return Err(TrajectoryError::Invalid(format!(
            "{} true positions, {} image points and {} errors",
            truth.len(),
            points.len(),
            report.em.errors_m.len()
        )));
    }
    let mut s = String::from(FLIGHT_CSV_HEADER);
    s.push('\n');
    let opt = |v: Option<f64>| v.map(|v| format!("{v:.4}")).unwrap_or_default();
    for (i, (p, t)) in points.iter().zip(truth).enumerate() {
        let (status, summary) = match &p.fix {
            FixOutcome::Accepted(f) => ("accepted", Some(f)),
            FixOutcome::Rejected(f) => ("rejected", Some(f)),
            FixOutcome::Failed { .. } => ("failed", None),
            FixOutcome::Skipped => ("skipped", None),
        };
        let stacked = summary.and_then(|f| f.stacked.as_ref());
        let _ = writeln!(
            s,
            "{i},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{status},{},{},{},{},{:.3},{},{},{},{},{:.3},{},{},{},{},{},{},{},{},{},{}",
            report.vo.distance_m[i],
            t.x,
            t.y,
            p.odometry_only.x,
            p.odometry_only.y,
            p.estimate.x,
            p.estimate.y,
            report.vo.errors_m[i],
            report.em.errors_m[i],
            opt(summary.map(|f| f.score)),
            opt(summary.map(|f| f.margin)),
            opt(summary.map(|f| f.z)),
            opt(p.emax_m),
            p.error_radius_m,
            u8::from(p.fix.is_accepted()),
            opt(summary.map(|f| f.position.x)),
            opt(summary.map(|f| f.position.y)),
            opt(summary.map(|f| f.position.distance(*t))),
            p.sigma_m,
            summary.map_or(String::new(), |f| u8::from(f.confident).to_string()),
            p.odometry_lost
                .as_deref()
                .unwrap_or_default()
                .replace([',', '\n', '\r'], ";"),
            opt(summary.and_then(|f| f.votes)),
            summary
                .map(|f| f.refused.join("; "))
                .unwrap_or_default()
                .replace([',', '\n', '\r'], ";"),
            stacked.map_or(String::new(), |k| k.frames.to_string()),
            opt(stacked.map(|k| k.margin)),
            opt(stacked.map(|k| k.z)),
            opt(stacked.map(|k| k.position.x)),
            opt(stacked.map(|k| k.position.y)),
            summary.map_or(String::new(), |f| u8::from(f.by_stack).to_string()),
        );
    }
    Ok(s)
}

/// Writes [`flight_csv`] to `path`, complete or not at all.
pub fn write_flight_csv(
    path: &Path,
    truth: &[Point],
    points: &[ImagePoint],
    report: &FlightReport,
) -> Result<(), TrajectoryError> {
    write_atomically(path, flight_csv(truth, points, report)?.as_bytes())
}
