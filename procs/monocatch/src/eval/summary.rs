//! The campaign's summary: the catch table by class next to the paper's, the reasons of the
//! misses, the outliers rejected and the catch point errors.

use std::collections::BTreeMap;
use std::fmt::Write;

use super::lockstep::ThrowRecord;

/// The paper's campaign (section VIII): caught out of 100 throws of each class.
pub const PAPER_CAUGHT_PERCENT: [(&str, f64); 3] =
    [("flying", 98.0), ("bouncing", 89.0), ("rolling", 98.0)];

/// Lower edges of the time-to-catch bins of the estimation error (s), latest first.
const TIME_TO_CATCH_BINS_S: [f64; 6] = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];

/// One class's line of the catch table.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ClassLine {
    /// Throws of the class.
    pub thrown: u32,
    /// Of them, those whose path enters the reachable workspace.
    pub reachable: u32,
    /// Of those, the ones caught.
    pub caught: u32,
}

impl ClassLine {
    /// Caught as a percentage of the reachable throws.
    pub fn caught_percent(&self) -> Option<f64> {
        (self.reachable > 0).then(|| 100.0 * f64::from(self.caught) / f64::from(self.reachable))
    }
}

/// Median and 95th percentile of a set of errors (m).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ErrorStats {
    /// How many values.
    pub count: usize,
    /// Median (m).
    pub median_m: f64,
    /// 95th percentile (m).
    pub p95_m: f64,
}

impl ErrorStats {
    fn of(mut values: Vec<f64>) -> Option<Self> {
        values.retain(|v| v.is_finite());
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
        Some(Self {
            count: values.len(),
            median_m: at(0.5),
            p95_m: at(0.95),
        })
    }
}

/// The summary of a campaign.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// The catch table, by class name.
    pub classes: BTreeMap<&'static str, ClassLine>,
    /// Every outcome and how often, over all throws.
    pub outcomes: BTreeMap<&'static str, u32>,
    /// Measurements left out as outliers, as a percentage of those taken (paper: 11.5 %).
    pub rejected_percent: Option<f64>,
    /// Catch point error of the final estimate over the reachable throws.
    pub final_catch_point_error: Option<ErrorStats>,
    /// Catch point error by time to catch (lower bin edge in s → errors of the estimates
    /// received that long or longer before the catch, up to the next edge).
    pub error_by_time_to_catch: Vec<(f64, Option<ErrorStats>)>,
    /// Throws in which the C4G drove off (a safety stop).
    pub throws_with_drive_off: u32,
}

impl Summary {
    /// Summarises the records of a campaign.
    pub fn of(records: &[ThrowRecord]) -> Self {
        let mut classes: BTreeMap<&'static str, ClassLine> = BTreeMap::new();
        let mut outcomes: BTreeMap<&'static str, u32> = BTreeMap::new();
        let (mut used, mut rejected) = (0u64, 0u64);
        let mut final_errors = Vec::new();
        let mut binned: Vec<Vec<f64>> = vec![Vec::new(); TIME_TO_CATCH_BINS_S.len()];
        let mut throws_with_drive_off = 0;
        for record in records {
            let line = classes.entry(record.class).or_default();
            line.thrown += 1;
            line.reachable += u32::from(record.reachable);
            line.caught += u32::from(record.outcome == "caught");
            *outcomes.entry(record.outcome).or_default() += 1;
            used += u64::from(record.measurements_used);
            rejected += u64::from(record.measurements_rejected);
            throws_with_drive_off +=
                u32::from(record.drive_offs.as_ref().is_some_and(|d| !d.is_empty()));
            if record.reachable {
                final_errors.extend(record.final_catch_point_error_m);
            }
            for grade in &record.estimates {
                let bin =
                    TIME_TO_CATCH_BINS_S.partition_point(|&edge| edge <= grade.time_to_catch_s);
                if bin > 0 {
                    binned[bin - 1].push(grade.catch_point_error_m);
                }
            }
        }
        let taken = used + rejected;
        Self {
            classes,
            outcomes,
            rejected_percent: (taken > 0).then(|| 100.0 * rejected as f64 / taken as f64),
            final_catch_point_error: ErrorStats::of(final_errors),
            error_by_time_to_catch: TIME_TO_CATCH_BINS_S
                .iter()
                .zip(binned)
                .map(|(&edge, errors)| (edge, ErrorStats::of(errors)))
                .collect(),
            throws_with_drive_off,
        }
    }

    /// The summary as the text table `monocatch eval` prints.
    pub fn table(&self, implementation: &str) -> String {
        let mut out = String::new();
        let percent = |p: Option<f64>| p.map_or("—".to_string(), |p| format!("{p:.1}%"));
        let _ = writeln!(out, "estimator: {implementation}");
        let _ = writeln!(
            out,
            "{:<10} {:>7} {:>10} {:>7} {:>8} {:>7}",
            "class", "thrown", "reachable", "caught", "rate", "paper"
        );
        let mut all = ClassLine::default();
        for (class, paper) in PAPER_CAUGHT_PERCENT {
            let line = self.classes.get(class).cloned().unwrap_or_default();
            all.thrown += line.thrown;
            all.reachable += line.reachable;
            all.caught += line.caught;
            let _ = writeln!(
                out,
                "{:<10} {:>7} {:>10} {:>7} {:>8} {:>6.0}%",
                class,
                line.thrown,
                line.reachable,
                line.caught,
                percent(line.caught_percent()),
                paper
            );
        }
        let _ = writeln!(
            out,
            "{:<10} {:>7} {:>10} {:>7} {:>8} {:>6.0}%",
            "all",
            all.thrown,
            all.reachable,
            all.caught,
            percent(all.caught_percent()),
            95.0
        );
        let _ = writeln!(out, "outcomes:");
        for (outcome, count) in &self.outcomes {
            let _ = writeln!(out, "  {outcome:<28} {count}");
        }
        let _ = writeln!(
            out,
            "measurements rejected as outliers: {} (paper: 11.5%)",
            percent(self.rejected_percent)
        );
        match &self.final_catch_point_error {
            Some(stats) => {
                let _ = writeln!(
                    out,
                    "final catch point error: median {:.1} cm, p95 {:.1} cm over {} throws",
                    stats.median_m * 100.0,
                    stats.p95_m * 100.0,
                    stats.count
                );
            }
            None => {
                let _ = writeln!(
                    out,
                    "final catch point error: no estimate with a catch point"
                );
            }
        }
        let _ = writeln!(out, "catch point error by time to catch:");
        for (edge, stats) in &self.error_by_time_to_catch {
            if let Some(stats) = stats {
                let _ = writeln!(
                    out,
                    "  ≥ {:.1} s: median {:.1} cm, p95 {:.1} cm ({} estimates)",
                    edge,
                    stats.median_m * 100.0,
                    stats.p95_m * 100.0,
                    stats.count
                );
            }
        }
        if self.throws_with_drive_off > 0 {
            let _ = writeln!(
                out,
                "throws with a C4G drive-off: {}",
                self.throws_with_drive_off
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(class: &'static str, outcome: &'static str, reachable: bool) -> ThrowRecord {
        let mut record = ThrowRecord::new(0, world::ThrowClass::Flying, reachable);
        record.class = class;
        record.outcome = outcome;
        record.final_catch_point_error_m = Some(0.01);
        record.measurements_used = 90;
        record.measurements_rejected = 10;
        record
    }

    #[test]
    fn rates_count_only_reachable_throws_and_rejections_are_a_share_of_all_taken() {
        let records = [
            record("flying", "caught", true),
            record("flying", "closed late", true),
            record("flying", "out of reach", false),
            record("rolling", "caught", true),
        ];
        let summary = Summary::of(&records);
        let flying = &summary.classes["flying"];
        assert_eq!((flying.thrown, flying.reachable, flying.caught), (3, 2, 1));
        assert_eq!(flying.caught_percent(), Some(50.0));
        assert_eq!(summary.classes["rolling"].caught_percent(), Some(100.0));
        assert_eq!(summary.rejected_percent, Some(10.0));
        assert_eq!(summary.outcomes["caught"], 2);
        let errors = summary.final_catch_point_error.expect("three reachable");
        assert_eq!(errors.count, 3);
        assert!(summary.table("paper").contains("50.0%"));
    }

    #[test]
    fn error_statistics_take_the_order_statistics() {
        let stats = ErrorStats::of((1..=21).map(f64::from).collect()).expect("values");
        assert_eq!(stats.median_m, 11.0);
        assert_eq!(stats.p95_m, 20.0);
        assert!(ErrorStats::of(vec![f64::NAN]).is_none());
    }
}
