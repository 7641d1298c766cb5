//! Estimators by name: how an experiment file's `- ukf` or
//! `- { name: ekf-fd, scheme: forward }` becomes an estimator in a run.
//!
//! **Adding an estimator is one file and one line.** The file implements
//! [`EstimatorDef`] — its `NAME`, its parameter type and their parsing, and a
//! `build` that is generic over the model and the sizes `N`, `M`, `U`. The line
//! is `.with::<YourDef>()` in [`builtin`]. Every plant then has it, and the
//! tables, plots and recordings pick it up by its label.
//!
//! ```
//! use estlab_estimators::{
//!     BuildContext, Estimator, EstimatorDef, EstimatorError, Innovation, ParamError,
//!     ParamReader, Registry, registry::Boxed,
//! };
//! use estlab_model::Model;
//! use nalgebra::{SMatrix, SVector};
//!
//! /// Believes the prior forever.
//! struct Stubborn<const N: usize, const M: usize>(SVector<f64, N>, SMatrix<f64, N, N>);
//!
//! impl<const N: usize, const M: usize, const U: usize> Estimator<N, M, U> for Stubborn<N, M> {
//!     fn name(&self) -> &str { "stubborn" }
//!     fn predict(&mut self, _: &SVector<f64, U>) -> Result<(), EstimatorError> { Ok(()) }
//!     fn update_masked(&mut self, _: &SVector<f64, M>, present: &[bool; M])
//!         -> Result<Innovation<M>, EstimatorError> {
//!         Ok(Innovation { nu: SVector::zeros(), s: SMatrix::identity(), present: *present })
//!     }
//!     fn state(&self) -> SVector<f64, N> { self.0 }
//!     fn covariance(&self) -> SMatrix<f64, N, N> { self.1 }
//!     fn last_innovation(&self) -> Option<Innovation<M>> { None }
//! }
//!
//! struct StubbornDef;
//! impl EstimatorDef for StubbornDef {
//!     const NAME: &'static str = "stubborn";
//!     const SUMMARY: &'static str = "keeps the prior";
//!     const PARAMS: &'static [&'static str] = &[];
//!     type Params = ();
//!     fn parse(_: &mut ParamReader<'_>, _n: usize) -> Result<(), ParamError> { Ok(()) }
//!     fn build<Mdl, const N: usize, const M: usize, const U: usize>(
//!         _: &(), ctx: &BuildContext<'_, Mdl, N, M, U>,
//!     ) -> Result<Boxed<N, M, U>, EstimatorError>
//!     where Mdl: Model<N, M, U> + Clone + 'static {
//!         Ok(Box::new(Stubborn::<N, M>(ctx.prior_mean, ctx.prior_cov)))
//!     }
//! }
//!
//! // The one line:
//! let registry = estlab_estimators::builtin::<estlab_model::Pendulum, 2, 1, 1>()
//!     .with::<StubbornDef>();
//! assert!(registry.get("stubborn").is_some());
//! ```

use crate::{
    AkhlaghiDef, CkfDef, EkfAnalytic, EkfFaerDef, EkfFd, EnkfDef, Estimator, EstimatorError,
    EtkfDef, IekfDef, ImmDef, LetkfDef, NaiveDiffDef, PfDef, RatePair, RtsEkfDef, RtsUkfDef,
    SageHusaDef, SrCkfDef, SrEkfDef, SrUkfDef, UkfDef, UkfFaerDef,
};
use estlab_model::Model;
use nalgebra::{SMatrix, SVector};
use std::any::Any;
use std::fmt;
use std::sync::Arc;

/// The built-in estimators for a model: **the one line per estimator**.
pub fn builtin<Mdl, const N: usize, const M: usize, const U: usize>() -> Registry<Mdl, N, M, U>
where
    Mdl: Model<N, M, U> + Clone + 'static,
{
    Registry::empty()
        .with::<EkfAnalytic>()
        .with::<EkfFd>()
        .with::<UkfDef>()
        .with::<NaiveDiffDef>()
        .with::<EkfFaerDef>()
        .with::<UkfFaerDef>()
        .with::<CkfDef>()
        .with::<IekfDef>()
        .with::<EnkfDef>()
        .with::<PfDef>()
        .with::<SageHusaDef>()
        .with::<AkhlaghiDef>()
        .with::<RtsEkfDef>()
        .with::<RtsUkfDef>()
        .with::<SrUkfDef>()
        .with::<SrCkfDef>()
        .with::<SrEkfDef>()
        .with::<ImmDef>()
        .with::<EtkfDef>()
        .with::<LetkfDef>()
}

/// A built estimator.
pub type Boxed<const N: usize, const M: usize, const U: usize> = Box<dyn Estimator<N, M, U>>;

/// What an estimator is built from in one run.
#[derive(Debug, Clone, Copy)]
pub struct BuildContext<'a, Mdl, const N: usize, const M: usize, const U: usize> {
    /// The filters' model (their belief about the plant and dt).
    pub model: &'a Mdl,
    /// Filter process noise `Q = q_scale · Q_true`.
    pub q: SMatrix<f64, N, N>,
    /// Filter measurement noise `R`.
    pub r: SMatrix<f64, M, M>,
    /// Prior mean `x̂₀`.
    pub prior_mean: SVector<f64, N>,
    /// Prior covariance `P₀`.
    pub prior_cov: SMatrix<f64, N, N>,
    /// The measured positions whose rates are states (for model-free estimators).
    pub rate_pairs: &'a [RatePair],
    /// For each reading, the state it measures directly (`x[k]` plus noise),
    /// or `None` (an expression of the state): where a localised filter puts it.
    pub direct: &'a [Option<usize>],
    /// The run's seed (for estimators with random numbers of their own; they key
    /// their streams by it and their label, never the plant's streams).
    pub seed: u64,
    /// The estimator's label in the experiment.
    pub label: &'a str,
}

/// A parameter value as written in an experiment file.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// A number.
    Number(f64),
    /// A string.
    Text(String),
    /// A boolean.
    Bool(bool),
    /// A list (`modes: [ … ]`, a matrix as a list of rows).
    List(Vec<ParamValue>),
    /// A map with string keys, in the file's order.
    Map(Vec<(String, ParamValue)>),
    /// Anything else (null, a map with a non-string key), described for the
    /// error message.
    Other(String),
}

/// A problem with one parameter: the field and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ParamError {
    /// The parameter's name.
    pub field: String,
    /// What was found and what is allowed.
    pub message: String,
}

impl ParamError {
    /// A problem with `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// The parameters given to one estimator entry, read by its [`EstimatorDef::parse`].
#[derive(Debug)]
pub struct ParamReader<'a> {
    given: &'a [(String, ParamValue)],
}

impl<'a> ParamReader<'a> {
    /// The parameters as given (name, value), besides `name`, `label`, `q_scale`.
    pub fn new(given: &'a [(String, ParamValue)]) -> Self {
        Self { given }
    }

    fn get(&self, key: &str) -> Option<&ParamValue> {
        self.given.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// A parameter's value as given, `None` if absent (lists and maps arrive as
    /// [`ParamValue::Other`], for the estimator to read).
    pub fn value(&self, key: &str) -> Option<&ParamValue> {
        self.get(key)
    }

    /// A number parameter, `None` if absent.
    pub fn number(&self, key: &str) -> Result<Option<f64>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(ParamValue::Number(v)) => Ok(Some(*v)),
            Some(other) => Err(ParamError::new(
                key,
                format!("{} is not a number", describe(other)),
            )),
        }
    }

    /// A whole-number parameter, `None` if absent.
    pub fn count(&self, key: &str) -> Result<Option<u64>, ParamError> {
        match self.number(key)? {
            None => Ok(None),
            Some(v) if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 2f64.powi(53) => {
                Ok(Some(v as u64))
            }
            Some(v) => Err(ParamError::new(
                key,
                format!("{v} is not allowed: a whole number ≥ 0 is required"),
            )),
        }
    }

    /// A string parameter, `None` if absent.
    pub fn string(&self, key: &str) -> Result<Option<String>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(ParamValue::Text(v)) => Ok(Some(v.clone())),
            Some(other) => Err(ParamError::new(
                key,
                format!("{} is not a string", describe(other)),
            )),
        }
    }

    /// The first parameter not in `accepts`, as the error an experiment reports.
    pub fn reject_unknown(&self, name: &str, accepts: &[&str]) -> Result<(), ParamError> {
        for (key, _) in self.given {
            if !accepts.contains(&key.as_str()) {
                let allowed = if accepts.is_empty() {
                    "none besides label and q_scale".to_string()
                } else {
                    accepts.join(", ")
                };
                return Err(ParamError::new(
                    key.clone(),
                    format!("`{name}` takes no `{key}` (its parameters: {allowed})"),
                ));
            }
        }
        Ok(())
    }
}

impl ParamValue {
    /// The value as an error message shows it: a number, a quoted string, a
    /// boolean, or "a list" / "a map".
    pub fn describe(&self) -> String {
        describe(self)
    }
}

fn describe(v: &ParamValue) -> String {
    match v {
        ParamValue::Number(x) => format!("{x}"),
        ParamValue::Text(s) => format!("\"{s}\""),
        ParamValue::Bool(b) => format!("{b}"),
        ParamValue::List(_) => "a list".to_string(),
        ParamValue::Map(_) => "a map".to_string(),
        ParamValue::Other(s) => s.clone(),
    }
}

/// An estimator as the registry knows it: one implementation per estimator file.
pub trait EstimatorDef: 'static {
    /// The registry name used in experiment files.
    const NAME: &'static str;
    /// One line for `estlab list` and error messages.
    const SUMMARY: &'static str;
    /// The parameters it accepts besides `name`, `label` and `q_scale`.
    const PARAMS: &'static [&'static str];
    /// Whether it uses the model and `Q` (and so takes part in a `q_scale` sweep).
    const MODEL_BASED: bool = true;
    /// Whether it adapts `Q` and `R` and reports them ([`Estimator::noise`]);
    /// an experiment with one gets the `q_*`/`r_*` columns.
    const ADAPTS_NOISE: bool = false;
    /// Whether every reading must measure one state directly (`x[k]` plus
    /// noise), its location: an experiment on another plant is refused.
    const NEEDS_DIRECT_READINGS: bool = false;
    /// Whether the estimates it reports are smoothed: each uses readings
    /// after its step, so the filtering Cramér–Rao bound does not bound it.
    const SMOOTHS: bool = false;
    /// Its parsed parameters.
    type Params: Clone + PartialEq + fmt::Debug + Send + Sync + 'static;
    /// Parses the parameters for a state of dimension `n` (unknown parameters
    /// have already been rejected).
    fn parse(params: &mut ParamReader<'_>, n: usize) -> Result<Self::Params, ParamError>;
    /// Builds the estimator for one run.
    fn build<Mdl, const N: usize, const M: usize, const U: usize>(
        params: &Self::Params,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError>
    where
        Mdl: Model<N, M, U> + Clone + 'static;
}

/// Parsed parameters of some estimator, comparable and printable.
pub trait AnyParams: Any + fmt::Debug + Send + Sync {
    /// `self == other` when `other` has the same type.
    fn eq_dyn(&self, other: &dyn AnyParams) -> bool;
    /// As `Any`, to downcast.
    fn as_any(&self) -> &dyn Any;
}

impl<T: Any + PartialEq + fmt::Debug + Send + Sync> AnyParams for T {
    fn eq_dyn(&self, other: &dyn AnyParams) -> bool {
        other.as_any().downcast_ref::<T>() == Some(self)
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

/// Parsed parameters, shared.
#[derive(Debug, Clone)]
pub struct Params(pub Arc<dyn AnyParams>);

impl PartialEq for Params {
    fn eq(&self, other: &Self) -> bool {
        self.0.eq_dyn(other.0.as_ref())
    }
}

impl Params {
    /// The parameters as `T`, if they are.
    pub fn get<T: 'static>(&self) -> Option<&T> {
        self.0.as_any().downcast_ref::<T>()
    }
}

type ParseFn = fn(&mut ParamReader<'_>, usize) -> Result<Params, ParamError>;
type BuildFn<Mdl, const N: usize, const M: usize, const U: usize> =
    fn(&Params, &BuildContext<'_, Mdl, N, M, U>) -> Result<Boxed<N, M, U>, EstimatorError>;

/// One registered estimator, monomorphised for a model.
pub struct Entry<Mdl, const N: usize, const M: usize, const U: usize> {
    /// Name used in experiment files.
    pub name: &'static str,
    /// One line for `estlab list` and errors.
    pub summary: &'static str,
    /// Parameters it accepts besides `name`, `label`, `q_scale`.
    pub accepts: &'static [&'static str],
    /// Whether it uses the model and `Q`.
    pub model_based: bool,
    /// Whether it adapts and reports `Q` and `R`.
    pub adapts_noise: bool,
    /// Whether every reading must measure one state directly.
    pub needs_direct_readings: bool,
    /// Whether its estimates are smoothed ([`EstimatorDef::SMOOTHS`]).
    pub smooths: bool,
    parse: ParseFn,
    build: BuildFn<Mdl, N, M, U>,
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Clone for Entry<Mdl, N, M, U> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<Mdl, const N: usize, const M: usize, const U: usize> Copy for Entry<Mdl, N, M, U> {}

impl<Mdl, const N: usize, const M: usize, const U: usize> fmt::Debug for Entry<Mdl, N, M, U> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Entry").field("name", &self.name).finish()
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Entry<Mdl, N, M, U> {
    /// Parses an entry's parameters for a state of dimension `n`: unknown ones are
    /// rejected first, then the estimator reads its own.
    pub fn parse(&self, given: &[(String, ParamValue)], n: usize) -> Result<Params, ParamError> {
        let mut reader = ParamReader::new(given);
        reader.reject_unknown(self.name, self.accepts)?;
        (self.parse)(&mut reader, n)
    }

    /// Builds the estimator for one run.
    pub fn build(
        &self,
        params: &Params,
        ctx: &BuildContext<'_, Mdl, N, M, U>,
    ) -> Result<Boxed<N, M, U>, EstimatorError> {
        (self.build)(params, ctx)
    }
}

fn parse_as<E: EstimatorDef>(p: &mut ParamReader<'_>, n: usize) -> Result<Params, ParamError> {
    Ok(Params(Arc::new(E::parse(p, n)?)))
}

fn build_as<E, Mdl, const N: usize, const M: usize, const U: usize>(
    params: &Params,
    ctx: &BuildContext<'_, Mdl, N, M, U>,
) -> Result<Boxed<N, M, U>, EstimatorError>
where
    E: EstimatorDef,
    Mdl: Model<N, M, U> + Clone + 'static,
{
    let p = params.get::<E::Params>().ok_or_else(|| {
        EstimatorError::InvalidParameter(format!(
            "parameters of another estimator given to {}",
            E::NAME
        ))
    })?;
    E::build(p, ctx)
}

/// The estimators an experiment on a model `Mdl` may name.
pub struct Registry<Mdl, const N: usize, const M: usize, const U: usize> {
    entries: Vec<Entry<Mdl, N, M, U>>,
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Clone for Registry<Mdl, N, M, U> {
    fn clone(&self) -> Self {
        Self {
            entries: self.entries.clone(),
        }
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> fmt::Debug for Registry<Mdl, N, M, U> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list()
            .entries(self.entries.iter().map(|e| e.name))
            .finish()
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Registry<Mdl, N, M, U>
where
    Mdl: Model<N, M, U> + Clone + 'static,
{
    /// No estimators.
    pub fn empty() -> Self {
        Self {
            entries: Vec::new(),
        }
    }

    /// Adds `E` (replacing an entry of the same name).
    pub fn with<E: EstimatorDef>(mut self) -> Self {
        self.entries.retain(|e| e.name != E::NAME);
        self.entries.push(Entry {
            name: E::NAME,
            summary: E::SUMMARY,
            accepts: E::PARAMS,
            model_based: E::MODEL_BASED,
            adapts_noise: E::ADAPTS_NOISE,
            needs_direct_readings: E::NEEDS_DIRECT_READINGS,
            smooths: E::SMOOTHS,
            parse: parse_as::<E>,
            build: build_as::<E, Mdl, N, M, U>,
        });
        self
    }
}

impl<Mdl, const N: usize, const M: usize, const U: usize> Registry<Mdl, N, M, U> {
    /// The entry called `name`.
    pub fn get(&self, name: &str) -> Option<&Entry<Mdl, N, M, U>> {
        self.entries.iter().find(|e| e.name == name)
    }

    /// All names, in registry order.
    pub fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|e| e.name).collect()
    }

    /// All entries.
    pub fn entries(&self) -> &[Entry<Mdl, N, M, U>] {
        &self.entries
    }
}
