//! The estimator registry: names in experiment files → estimators in a run.
//!
//! Adding an estimator: implement [`estlab_estimators::Estimator<2, 1>`] in a new
//! file, write a `build` function with the [`BuildFn`] signature, and add one
//! [`Entry`] line to [`Registry::builtin`].

use crate::config::{EstimatorCfg, Prior};
use estlab_estimators::{
    Ekf, Estimator, EstimatorError, FdScheme, JacobianSource, NaiveDiff, SigmaWeights, Ukf,
    UkfParams,
};
use estlab_model::Pendulum;
use nalgebra::{Matrix1, Matrix2};

/// What an estimator is built from in one run.
#[derive(Debug, Clone, Copy)]
pub struct BuildContext<'a> {
    /// The filters' model (their belief about the plant and dt).
    pub model: Pendulum,
    /// Filter process noise `Q = q_scale · Q_true`.
    pub q: Matrix2<f64>,
    /// Filter measurement noise `R = σ_z²`.
    pub r: f64,
    /// The prior.
    pub prior: &'a Prior,
    /// The estimator's parameters.
    pub params: &'a Params,
}

/// A built estimator for the pendulum.
pub type Boxed = Box<dyn Estimator<2, 1>>;
/// Builds an estimator for one run.
pub type BuildFn = fn(&BuildContext<'_>) -> Result<Boxed, EstimatorError>;

/// Estimator-specific parameters parsed from the file.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Params {
    /// None beyond `q_scale`.
    #[default]
    None,
    /// `ekf-fd`: the difference scheme.
    Fd(FdScheme),
    /// `ukf`: sigma-point parameters.
    Ukf(UkfParams),
}

/// A checked estimator choice: which entry, with which parameters.
#[derive(Debug, Clone)]
pub struct EstimatorKind {
    /// Registry name.
    pub name: &'static str,
    /// Parameters.
    pub params: Params,
    /// Whether it uses the model (and so `Q`); `naive-diff` does not.
    pub model_based: bool,
    build: BuildFn,
}

/// Two kinds are equal when they name the same entry with the same parameters
/// (builder pointers are not comparable).
impl PartialEq for EstimatorKind {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
            && self.params == other.params
            && self.model_based == other.model_based
    }
}

impl EstimatorKind {
    /// Whether the estimator uses the model and `Q` (and so takes part in a sweep).
    pub fn is_model_based(&self) -> bool {
        self.model_based
    }

    /// Builds the estimator for one run.
    pub fn build(&self, ctx: &BuildContext<'_>) -> Result<Boxed, EstimatorError> {
        (self.build)(ctx)
    }
}

/// One registry line.
#[derive(Debug, Clone, Copy)]
pub struct Entry {
    /// Name used in experiment files.
    pub name: &'static str,
    /// One line for `estlab list` and errors.
    pub summary: &'static str,
    /// Parameter fields it accepts besides `name`, `label`, `q_scale`.
    pub accepts: &'static [&'static str],
    /// Whether it uses the model and `Q`.
    pub model_based: bool,
    /// Builder.
    pub build: BuildFn,
}

/// The estimators an experiment may name.
#[derive(Debug, Clone)]
pub struct Registry {
    entries: Vec<Entry>,
}

impl Default for Registry {
    fn default() -> Self {
        Self::builtin()
    }
}

impl Registry {
    /// The four estimators of `shared/DOMAIN.md`.
    pub fn builtin() -> Self {
        Self {
            entries: vec![
                Entry {
                    name: "ekf-analytic",
                    summary: "EKF, analytical Jacobian, Joseph update",
                    accepts: &[],
                    model_based: true,
                    build: build_ekf,
                },
                Entry {
                    name: "ekf-fd",
                    summary: "EKF, finite-difference Jacobian (scheme: central|forward)",
                    accepts: &["scheme"],
                    model_based: true,
                    build: build_ekf,
                },
                Entry {
                    name: "ukf",
                    summary: "UKF, Merwe scaled sigma points (alpha, beta, kappa)",
                    accepts: &["alpha", "beta", "kappa"],
                    model_based: true,
                    build: build_ukf,
                },
                Entry {
                    name: "naive-diff",
                    summary: "last angle and difference quotient, no model",
                    accepts: &[],
                    model_based: false,
                    build: build_naive,
                },
            ],
        }
    }

    /// Adds an entry (tests register deliberately broken estimators this way).
    pub fn with(mut self, entry: Entry) -> Self {
        self.entries.push(entry);
        self
    }

    /// The entry called `name`.
    pub fn get(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.name == name)
    }

    /// All names, in registry order.
    pub fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|e| e.name).collect()
    }

    /// All entries.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }
}

impl Entry {
    /// Parses the entry's parameters from a file entry; `Err((field, message))`.
    pub fn parse(&self, e: &EstimatorCfg) -> Result<EstimatorKind, (String, String)> {
        let given = [
            ("scheme", e.scheme.is_some()),
            ("alpha", e.alpha.is_some()),
            ("beta", e.beta.is_some()),
            ("kappa", e.kappa.is_some()),
        ];
        for (field, present) in given {
            if present && !self.accepts.contains(&field) {
                let allowed = if self.accepts.is_empty() {
                    "none besides label and q_scale".to_string()
                } else {
                    self.accepts.join(", ")
                };
                return Err((
                    field.into(),
                    format!(
                        "`{}` takes no `{field}` (its parameters: {allowed})",
                        self.name
                    ),
                ));
            }
        }
        let params = if self.accepts.contains(&"scheme") {
            Params::Fd(match e.scheme.as_deref() {
                None | Some("central") => FdScheme::Central,
                Some("forward") => FdScheme::Forward,
                Some(other) => {
                    return Err((
                        "scheme".into(),
                        format!("unknown scheme `{other}` (allowed: central, forward)"),
                    ));
                }
            })
        } else if self.accepts.contains(&"alpha") {
            let d = UkfParams::default();
            let p = UkfParams {
                alpha: e.alpha.unwrap_or(d.alpha),
                beta: e.beta.unwrap_or(d.beta),
                kappa: e.kappa.or(d.kappa),
            };
            let field = if e.kappa.is_some() { "kappa" } else { "alpha" };
            SigmaWeights::new(2, &p).map_err(|err| (field.to_string(), err.to_string()))?;
            Params::Ukf(p)
        } else {
            Params::None
        };
        Ok(EstimatorKind {
            name: self.name,
            params,
            model_based: self.model_based,
            build: self.build,
        })
    }
}

fn build_ekf(ctx: &BuildContext<'_>) -> Result<Boxed, EstimatorError> {
    let (name, jacobian) = match ctx.params {
        Params::Fd(scheme) => ("ekf-fd", JacobianSource::FiniteDifference(*scheme)),
        _ => ("ekf-analytic", JacobianSource::Analytic),
    };
    Ok(Box::new(Ekf::new(
        name,
        ctx.model,
        jacobian,
        ctx.q,
        Matrix1::new(ctx.r),
        ctx.prior.mean,
        ctx.prior.cov,
    )?))
}

fn build_ukf(ctx: &BuildContext<'_>) -> Result<Boxed, EstimatorError> {
    let params = match ctx.params {
        Params::Ukf(p) => *p,
        _ => UkfParams::default(),
    };
    Ok(Box::new(Ukf::new(
        ctx.model,
        params,
        ctx.q,
        Matrix1::new(ctx.r),
        ctx.prior.mean,
        ctx.prior.cov,
    )?))
}

fn build_naive(ctx: &BuildContext<'_>) -> Result<Boxed, EstimatorError> {
    Ok(Box::new(NaiveDiff::new(
        ctx.model.dt,
        ctx.r,
        ctx.prior.mean,
        ctx.prior.cov,
    )?))
}
