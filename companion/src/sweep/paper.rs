//! The published numbers every sweep is set beside, apart so they can be checked against the paper.

/// One row of the paper's Table I.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    pub scenario: u8,
    pub n: usize,
    pub d: f64,
    pub alpha_deg: f64,
    pub average_error: f64,
    pub min_distance: f64,
    pub average_consecutive: f64,
}

/// Table I as published.
pub const TABLE_I: [PaperRow; 5] = [
    PaperRow {
        scenario: 1,
        n: 3,
        d: 1.0,
        alpha_deg: 135.0,
        average_error: 0.12333,
        min_distance: 0.48557,
        average_consecutive: 0.98788,
    },
    PaperRow {
        scenario: 2,
        n: 5,
        d: 1.0,
        alpha_deg: 135.0,
        average_error: 0.12068,
        min_distance: 0.37383,
        average_consecutive: 0.96575,
    },
    PaperRow {
        scenario: 3,
        n: 3,
        d: 0.8,
        alpha_deg: 150.0,
        average_error: 0.10942,
        min_distance: 0.48988,
        average_consecutive: 0.87599,
    },
    PaperRow {
        scenario: 4,
        n: 3,
        d: 1.0,
        alpha_deg: 144.0,
        average_error: 0.13666,
        min_distance: 0.47581,
        average_consecutive: 1.0943,
    },
    PaperRow {
        scenario: 5,
        n: 5,
        d: 0.8,
        alpha_deg: 135.0,
        average_error: 0.111,
        min_distance: 0.41279,
        average_consecutive: 0.88913,
    },
];

/// The Table I row with the same n, d and alpha, if any.
pub fn paper_row(n: usize, d: f64, alpha_deg: f64) -> Option<PaperRow> {
    TABLE_I
        .iter()
        .copied()
        .find(|r| r.n == n && (r.d - d).abs() < 1e-9 && (r.alpha_deg - alpha_deg).abs() < 1e-6)
}

/// alpha as the paper writes it (3π/4) when it is a simple fraction of π, else degrees.
pub fn alpha_label(alpha_deg: f64) -> String {
    for q in 1..=12u32 {
        let p = alpha_deg * q as f64 / 180.0;
        if (p - p.round()).abs() < 1e-9 && p.round() >= 1.0 {
            let p = p.round() as u32;
            return match (p, q) {
                (1, 1) => "π".to_owned(),
                (1, q) => format!("π/{q}"),
                (p, 1) => format!("{p}π"),
                (p, q) => format!("{p}π/{q}"),
            };
        }
    }
    format!("{alpha_deg}°")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alpha_reads_as_in_the_paper() {
        assert_eq!(alpha_label(135.0), "3π/4");
        assert_eq!(alpha_label(150.0), "5π/6");
        assert_eq!(alpha_label(144.0), "4π/5");
        assert_eq!(alpha_label(180.0), "π");
        assert_eq!(alpha_label(137.5), "137.5°");
    }

    #[test]
    fn every_table_row_is_found_by_its_parameters() {
        for r in TABLE_I {
            assert_eq!(paper_row(r.n, r.d, r.alpha_deg), Some(r));
        }
        assert_eq!(paper_row(7, 0.8, 135.0), None);
    }
}
