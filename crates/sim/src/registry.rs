//! The estimators every plant offers: one [`estlab_estimators::Registry`] per
//! plant, all filled from the same list ([`estlab_estimators::builtin`]).
//!
//! Adding an estimator: one file in `crates/estimators/src/` implementing
//! [`EstimatorDef`] and one line in [`estlab_estimators::builtin`]. A test can add
//! a throwaway one with [`Registry::with`].

#[cfg(doc)]
use estlab_estimators::EstimatorDef;

/// [`Registry`] from `plant_table!`: one field per plant; internal:
/// invoked once, in `registry.rs`.
#[doc(hidden)]
#[macro_export]
macro_rules! registry_from_table {
    (() $( $variant:ident($ty:ty; $n:literal, $m:literal, $u:literal; $field:ident; $kind:literal; $doc:literal) ),+ $(,)?) => {
        /// The estimators an experiment may name, for every plant.
        #[derive(Debug, Clone)]
        pub struct Registry {
            $(
                #[doc = $doc]
                pub $field: ::estlab_estimators::registry::Registry<<$ty as $crate::plants::Plant<$n, $m, $u>>::Model, $n, $m, $u>,
            )+
        }

        impl Registry {
            /// The built-in estimators.
            pub fn builtin() -> Self {
                Self { $( $field: ::estlab_estimators::builtin(), )+ }
            }

            /// Adds `E` for every plant.
            pub fn with<E: ::estlab_estimators::EstimatorDef>(self) -> Self {
                Self { $( $field: self.$field.with::<E>(), )+ }
            }
        }
    };
}

plant_table!(registry_from_table!());

impl Default for Registry {
    fn default() -> Self {
        Self::builtin()
    }
}

impl Registry {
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
