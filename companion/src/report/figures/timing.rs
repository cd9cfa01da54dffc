//! The message timing of a flight or soak (timing.jsonl, timing.json), in the layout of the
//! other figures: the position stream's rate and inter-arrival per window, its inter-arrival
//! histogram, the set-point latency, every gap and lossy window per sender, and the process's
//! memory. A soak's verdict is about these numbers; the figures show where it came from.

mod distribution;
mod gaps;
mod over_time;

use crate::report::plot::*;
use crate::report::timing_data::{TimingData, position};
use plotters::prelude::*;

pub const RATE_SVG: &str = "timing_rate.svg";
pub const INTERARRIVAL_SVG: &str = "timing_interarrival.svg";
pub const HISTOGRAM_SVG: &str = "timing_histogram.svg";
pub const LATENCY_CDF_SVG: &str = "timing_latency_cdf.svg";
pub const GAPS_SVG: &str = "timing_gaps.svg";
pub const RSS_SVG: &str = "timing_rss.svg";
/// Every timing figure there is: those a report does not draw are removed from the run
/// directory, so an earlier report's figures do not outlive their data.
pub const ALL_SVGS: [&str; 6] = [
    RATE_SVG,
    INTERARRIVAL_SVG,
    HISTOGRAM_SVG,
    LATENCY_CDF_SVG,
    GAPS_SVG,
    RSS_SVG,
];

/// A drawn figure and what index.html says under it (which depends on the data: the gap
/// count, the limits).
pub struct Drawn {
    pub svg: String,
    pub caption: String,
}

pub type Draw = fn(&TimingData) -> FigResult<Drawn>;

const LIMIT: RGBColor = RGBColor(0x00, 0x00, 0x00);
/// Windows a soak did not judge: a light band behind the data.
const UNJUDGED: RGBColor = RGBColor(0xE4, 0xE4, 0xE4);

/// The figures the data allow, in the order index.html shows them: each is left out when
/// the run has nothing for it (no latency on a virtual clock, no memory readings).
pub fn planned(t: &TimingData) -> Vec<(&'static str, Draw)> {
    let mut out: Vec<(&'static str, Draw)> = Vec::new();
    if t.windows
        .iter()
        .any(|w| w.sources.iter().any(|s| position(s).is_some()))
    {
        out.push((RATE_SVG, over_time::rate));
        out.push((INTERARRIVAL_SVG, over_time::interarrival));
    }
    if !distribution::summed_buckets(&t.run).is_empty() {
        out.push((HISTOGRAM_SVG, distribution::histogram));
    }
    if t.run
        .setpoints
        .iter()
        .any(|s| distribution::total(&s.latency_buckets) > 0.0)
    {
        out.push((LATENCY_CDF_SVG, distribution::latency_cdf));
    }
    out.push((GAPS_SVG, gaps::gaps));
    if t.windows.iter().any(|w| w.rss_kib.is_some()) {
        out.push((RSS_SVG, over_time::rss));
    }
    out
}

pub(super) use crate::report::plot::draw_line;

/// The legend of every named series once, and the band of unjudged windows if drawn.
fn legend_of<'a>(series: impl IntoIterator<Item = &'a Series>, bands: bool) -> Vec<LegendEntry> {
    let mut entries: Vec<LegendEntry> = Vec::new();
    for s in series {
        if s.label.is_empty() || entries.iter().any(|e| e.label == s.label) {
            continue;
        }
        let swatch = if s.dashed {
            Swatch::Dashed(s.color)
        } else {
            Swatch::Line(s.color)
        };
        entries.push(LegendEntry::new(s.label.clone(), swatch));
    }
    if bands {
        entries.push(LegendEntry::new(
            "window not judged",
            Swatch::Fill(UNJUDGED),
        ));
    }
    entries
}
