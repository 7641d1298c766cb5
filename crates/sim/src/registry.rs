//! The estimators every plant offers: one [`estlab_estimators::Registry`] per
//! plant, all filled from the same list ([`estlab_estimators::builtin`]).
//!
//! Adding an estimator: one file in `crates/estimators/src/` implementing
//! [`EstimatorDef`] and one line in [`estlab_estimators::builtin`]. A test can add
//! a throwaway one with [`Registry::with`].

use crate::plants::camera::CameraModel;
use crate::plants::cart_pole::CartPoleModel;
use crate::plants::chain::ChainModel;
use crate::plants::dfki::DfkiModel;
use crate::plants::pendulum::PendulumModel;
use estlab_estimators::registry::Registry as EstimatorRegistry;
use estlab_estimators::{EstimatorDef, builtin};
use estlab_model::compiled::CompiledModel;

/// The estimators an experiment may name, for every plant.
#[derive(Debug, Clone)]
pub struct Registry {
    /// For the pendulum.
    pub pendulum: EstimatorRegistry<PendulumModel, 2, 1, 1>,
    /// For the cart-pole.
    pub cart_pole: EstimatorRegistry<CartPoleModel, 4, 2, 1>,
    /// For the chain of 10 pendulums.
    pub chain10: EstimatorRegistry<ChainModel<10>, 20, 10, 10>,
    /// For the chain of 32 pendulums.
    pub chain32: EstimatorRegistry<ChainModel<32>, 64, 32, 32>,
    /// For the DFKI rig.
    pub dfki: EstimatorRegistry<DfkiModel, 2, 1, 1>,
    /// For the pendulum read by a tip camera.
    pub camera: EstimatorRegistry<CameraModel, 2, 2, 1>,
    /// For model files with 2 states, 1 reading, 1 input.
    pub model_2x1x1: EstimatorRegistry<CompiledModel<2, 1, 1>, 2, 1, 1>,
    /// For model files with 3 states, 2 readings, 2 inputs.
    pub model_3x2x2: EstimatorRegistry<CompiledModel<3, 2, 2>, 3, 2, 2>,
    /// For model files with 4 states, 2 readings, 1 input.
    pub model_4x2x1: EstimatorRegistry<CompiledModel<4, 2, 1>, 4, 2, 1>,
}

impl Default for Registry {
    fn default() -> Self {
        Self::builtin()
    }
}

impl Registry {
    /// The built-in estimators.
    pub fn builtin() -> Self {
        Self {
            pendulum: builtin(),
            cart_pole: builtin(),
            chain10: builtin(),
            chain32: builtin(),
            dfki: builtin(),
            camera: builtin(),
            model_2x1x1: builtin(),
            model_3x2x2: builtin(),
            model_4x2x1: builtin(),
        }
    }

    /// Adds `E` for every plant.
    pub fn with<E: EstimatorDef>(self) -> Self {
        Self {
            pendulum: self.pendulum.with::<E>(),
            cart_pole: self.cart_pole.with::<E>(),
            chain10: self.chain10.with::<E>(),
            chain32: self.chain32.with::<E>(),
            dfki: self.dfki.with::<E>(),
            camera: self.camera.with::<E>(),
            model_2x1x1: self.model_2x1x1.with::<E>(),
            model_3x2x2: self.model_3x2x2.with::<E>(),
            model_4x2x1: self.model_4x2x1.with::<E>(),
        }
    }

    /// The names, in registry order.
    pub fn names(&self) -> Vec<&'static str> {
        self.pendulum.names()
    }

    /// `(name, summary)` of every estimator.
    pub fn summaries(&self) -> Vec<(&'static str, &'static str)> {
        self.pendulum
            .entries()
            .iter()
            .map(|e| (e.name, e.summary))
            .collect()
    }
}
