//! The Monte-Carlo consistency test: run-averaged NEES and NIS per time step.
//!
//! Runs are added in run order, so the sums — and everything computed from them —
//! do not depend on how the runs were scheduled.

use crate::chi2::{Band, monte_carlo_band};
use std::ops::Range;

/// Sums of NEES and NIS per step over the completed runs added so far.
#[derive(Debug, Clone, PartialEq)]
pub struct ConsistencyAcc {
    nees_sum: Vec<f64>,
    nis_sum: Vec<f64>,
    nis_count: Vec<u32>,
    runs: usize,
    nees_dof: usize,
    nis_dof: Vec<usize>,
}

impl ConsistencyAcc {
    /// An empty accumulator for runs of `steps` steps of a 2-state, 1-reading
    /// plant (NEES χ²(2), NIS χ²(1)).
    pub fn new(steps: usize) -> Self {
        Self::with_dof(steps, 2, vec![1; steps])
    }

    /// An empty accumulator for runs of `steps` steps, NEES with `nees_dof`
    /// degrees of freedom and NIS with `nis_dof[k]` at step `k` (the number of
    /// readings that arrive there; sensors may run at different rates).
    pub fn with_dof(steps: usize, nees_dof: usize, nis_dof: Vec<usize>) -> Self {
        Self {
            nees_sum: vec![0.0; steps],
            nis_sum: vec![0.0; steps],
            nis_count: vec![0; steps],
            runs: 0,
            nees_dof,
            nis_dof,
        }
    }

    /// Adds one completed run (its NEES at every step, its NIS where defined).
    /// Runs of another length, or with a non-finite NEES, are rejected (`false`).
    pub fn add(&mut self, nees: &[f64], nis: &[Option<f64>]) -> bool {
        if nees.len() != self.nees_sum.len()
            || nis.len() != nees.len()
            || !nees.iter().all(|v| v.is_finite())
        {
            return false;
        }
        for (s, v) in self.nees_sum.iter_mut().zip(nees) {
            *s += v;
        }
        for ((s, c), v) in self.nis_sum.iter_mut().zip(&mut self.nis_count).zip(nis) {
            if let Some(v) = v {
                *s += v;
                *c += 1;
            }
        }
        self.runs += 1;
        true
    }

    /// Runs added.
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// The per-step averages and bands.
    pub fn finish(&self) -> Consistency {
        let n = self.runs as f64;
        let anees = self
            .nees_sum
            .iter()
            .map(|s| if self.runs > 0 { s / n } else { f64::NAN })
            .collect();
        let anis = self
            .nis_sum
            .iter()
            .zip(&self.nis_count)
            .map(|(s, &c)| (c > 0).then(|| s / f64::from(c)))
            .collect();
        // The NIS band of the most common number of readings per update (all of
        // them, for sensors sharing one rate), and the band of every step.
        let mut dofs: Vec<usize> = self.nis_dof.iter().copied().filter(|d| *d > 0).collect();
        dofs.sort_unstable();
        let common = dofs
            .chunk_by(|a, b| a == b)
            .max_by_key(|c| c.len())
            .map_or(1, |c| c[0]);
        Consistency {
            runs: self.runs,
            anees,
            anis,
            nees_band: monte_carlo_band(self.runs, self.nees_dof),
            nis_band: monte_carlo_band(self.runs, common),
            // Steps without readings carry the common band (they have no ANIS).
            nis_bands: self
                .nis_dof
                .iter()
                .map(|&d| monte_carlo_band(self.runs, if d == 0 { common } else { d }))
                .collect(),
        }
    }
}

/// ANEES and ANIS per step with their 95 % bands for the number of runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Consistency {
    /// Completed runs averaged.
    pub runs: usize,
    /// ANEES per step.
    pub anees: Vec<f64>,
    /// ANIS per update step.
    pub anis: Vec<Option<f64>>,
    /// Band of ANEES (χ²(2N)/N), `None` without runs.
    pub nees_band: Option<Band>,
    /// Band of ANIS (χ²(N·m)/N) for the most common number `m` of readings.
    pub nis_band: Option<Band>,
    /// Band of ANIS at every step (for that step's number of readings).
    pub nis_bands: Vec<Option<Band>>,
}

impl Consistency {
    /// Share of the steps in `range` whose ANEES lies in its band (NaN if empty).
    pub fn anees_in_band(&self, range: Range<usize>) -> f64 {
        share_in(
            self.anees.get(range).unwrap_or(&[]).iter().copied(),
            self.nees_band,
        )
    }

    /// The ANIS of the update steps in `range`.
    fn anis_of_updates(&self, range: Range<usize>) -> impl Iterator<Item = f64> + '_ {
        self.anis
            .get(range)
            .unwrap_or(&[])
            .iter()
            .flatten()
            .copied()
    }

    /// Share of the update steps in `range` whose ANIS lies in its band (each
    /// step's own band).
    pub fn anis_in_band(&self, range: Range<usize>) -> f64 {
        if self.nis_band.is_none() {
            return f64::NAN;
        }
        let (mut inside, mut n) = (0usize, 0usize);
        for k in range {
            if let (Some(Some(v)), Some(Some(band))) = (self.anis.get(k), self.nis_bands.get(k)) {
                n += 1;
                inside += usize::from(band.contains(*v));
            }
        }
        if n == 0 {
            f64::NAN
        } else {
            inside as f64 / n as f64
        }
    }

    /// Time average of ANEES over `range`.
    pub fn mean_anees(&self, range: Range<usize>) -> f64 {
        crate::stats::mean(self.anees.get(range).unwrap_or(&[]).iter().copied())
    }

    /// Average of ANIS over the update steps in `range`.
    pub fn mean_anis(&self, range: Range<usize>) -> f64 {
        crate::stats::mean(self.anis_of_updates(range))
    }
}

fn share_in(values: impl Iterator<Item = f64>, band: Option<Band>) -> f64 {
    let Some(band) = band else { return f64::NAN };
    let (mut inside, mut n) = (0usize, 0usize);
    for v in values {
        n += 1;
        inside += usize::from(band.contains(v));
    }
    if n == 0 {
        f64::NAN
    } else {
        inside as f64 / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_and_shares_by_hand() {
        let mut acc = ConsistencyAcc::new(4);
        assert!(acc.add(&[1.0, 2.0, 3.0, 10.0], &[Some(1.0), None, Some(0.2), None]));
        assert!(acc.add(&[3.0, 2.0, 1.0, 10.0], &[Some(3.0), None, Some(0.4), None]));
        assert!(
            !acc.add(&[1.0, f64::NAN, 1.0, 1.0], &[None; 4]),
            "non-finite NEES is rejected"
        );
        assert!(!acc.add(&[1.0; 3], &[None; 3]), "wrong length is rejected");
        let c = acc.finish();
        assert_eq!(c.runs, 2);
        assert_eq!(c.anees, vec![2.0, 2.0, 2.0, 10.0]);
        assert_eq!(
            c.anis,
            vec![Some(2.0), None, Some(0.30000000000000004), None]
        );
        // N = 2: band of χ²(4)/2 ≈ [0.242, 5.572]; three of four steps inside.
        let band = c.nees_band.unwrap();
        assert!(
            (band.lo - 0.4844 / 2.0).abs() < 1e-3 && (band.hi - 11.143 / 2.0).abs() < 1e-3,
            "{band:?}"
        );
        assert_eq!(c.anees_in_band(0..4), 0.75);
        assert_eq!(c.mean_anees(0..3), 2.0);
        // NIS band χ²(2)/2 = [0.0253, 3.689]: both update steps inside.
        assert_eq!(c.anis_in_band(0..4), 1.0);
        assert!(c.anis_in_band(1..2).is_nan(), "no update step in range");
    }

    #[test]
    fn nis_bands_follow_the_readings_of_each_step() {
        // Two sensors: both read at step 0, one at step 2, none at steps 1 and 3.
        let mut acc = ConsistencyAcc::with_dof(4, 4, vec![2, 0, 1, 0]);
        for _ in 0..100 {
            assert!(acc.add(&[4.0; 4], &[Some(2.0), None, Some(1.0), None]));
        }
        let c = acc.finish();
        let (two, one) = (
            monte_carlo_band(100, 2).unwrap(),
            monte_carlo_band(100, 1).unwrap(),
        );
        assert_eq!(c.nees_band, monte_carlo_band(100, 4));
        assert_eq!(c.nis_bands[0], Some(two));
        assert_eq!(c.nis_bands[2], Some(one));
        // Ties between 2 and 1 readings: the common band is one of them, and the
        // steps without readings carry it.
        assert_eq!(c.nis_bands[1], c.nis_band);
        // ANIS 2 is inside the χ²(200)/100 band, ANIS 1 inside χ²(100)/100: both
        // update steps in band, each judged against its own band.
        assert_eq!(c.anis_in_band(0..4), 1.0);
        assert!(!one.contains(2.0), "the test must tell the bands apart");
    }
}
