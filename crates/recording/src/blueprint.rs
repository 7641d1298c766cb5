//! The layout a recording opens on in the viewer, written as blueprint
//! archetypes.
//!
//! The SDK's `Blueprint` builder (0.36) cannot set a time series' legend or a
//! 2D view's visual bounds (those setters exist only in the Python SDK), so
//! estlab writes the same archetypes itself: containers, views with their
//! contents, and per-view properties (`PlotLegend`, `VisualBounds2D`). The
//! ids are numbered, not random, so a recording's blueprint is the same on
//! every run.

use crate::rerun;
use crate::stream::{ChunkError, Rec};
use crate::{RecordingError, fail};
use estlab_sim::Experiment;
use re_sdk_types::blueprint::archetypes as bp;
use re_sdk_types::blueprint::components as bc;
use re_sdk_types::datatypes;
use rerun::{AsComponents, SerializedComponentBatch};
use std::path::Path;

/// A node of the layout: a view, or a container of nodes.
pub enum Node {
    /// A view of `class` (`TimeSeries`, `2D`, `TextDocument`) showing
    /// `origin/**`, with its properties (archetype name, components).
    View {
        /// The view class.
        class: &'static str,
        /// The name shown on its tab.
        name: String,
        /// The entity subtree it shows.
        origin: String,
        /// Its blueprint properties, by archetype.
        properties: Vec<(&'static str, Vec<SerializedComponentBatch>)>,
    },
    /// Children side by side, stacked, or as tabs; a side-by-side
    /// container's column widths in proportion to `shares` (empty: equal).
    Container {
        /// Horizontal, vertical or tabs.
        kind: bc::ContainerKind,
        /// The nodes inside, in order.
        children: Vec<Node>,
        /// The columns' relative widths (empty: equal).
        shares: Vec<f32>,
    },
}

impl Node {
    /// A time series view whose legend is hidden: the estimators' colours are
    /// keyed in the plant view, and hovering a line names it.
    pub fn time_series(name: impl Into<String>, origin: impl Into<String>) -> Self {
        let legend = bp::PlotLegend::new().with_visible(false);
        Node::View {
            class: "TimeSeries",
            name: name.into(),
            origin: origin.into(),
            properties: vec![("PlotLegend", legend.as_serialized_batches())],
        }
    }

    /// A 2D view, framed on `bounds` (`[x_min, x_max, y_min, y_max]`) when
    /// given, on everything in it otherwise.
    pub fn spatial_2d(
        name: impl Into<String>,
        origin: impl Into<String>,
        bounds: Option<[f64; 4]>,
    ) -> Self {
        let properties = bounds
            .map(|[x0, x1, y0, y1]| {
                let range = datatypes::Range2D {
                    x_range: datatypes::Range1D([x0, x1]),
                    y_range: datatypes::Range1D([y0, y1]),
                };
                (
                    "VisualBounds2D",
                    bp::VisualBounds2D::new(range).as_serialized_batches(),
                )
            })
            .into_iter()
            .collect();
        Node::View {
            class: "2D",
            name: name.into(),
            origin: origin.into(),
            properties,
        }
    }

    /// A view of the text documents below `origin`.
    pub fn text(name: impl Into<String>, origin: impl Into<String>) -> Self {
        Node::View {
            class: "TextDocument",
            name: name.into(),
            origin: origin.into(),
            properties: Vec::new(),
        }
    }

    /// Side by side, equally wide.
    pub fn horizontal(children: Vec<Node>) -> Self {
        Node::Container {
            kind: bc::ContainerKind::Horizontal,
            children,
            shares: Vec::new(),
        }
    }

    /// Side by side, the columns as wide as `shares` say.
    pub fn columns(children: Vec<Node>, shares: Vec<f32>) -> Self {
        Node::Container {
            kind: bc::ContainerKind::Horizontal,
            children,
            shares,
        }
    }

    /// Stacked, equally tall.
    pub fn vertical(children: Vec<Node>) -> Self {
        Node::Container {
            kind: bc::ContainerKind::Vertical,
            children,
            shares: Vec::new(),
        }
    }

    /// As tabs.
    pub fn tabs(children: Vec<Node>) -> Self {
        Node::Container {
            kind: bc::ContainerKind::Tabs,
            children,
            shares: Vec::new(),
        }
    }

    /// Logs this node (children first) with ids numbered from `next`;
    /// returns its blueprint path and id.
    fn log(&self, rec: &Rec, next: &mut u128) -> Result<(String, datatypes::Uuid), ChunkError> {
        *next += 1;
        let id = datatypes::Uuid {
            bytes: next.to_be_bytes(),
        };
        let hex = uuid_string(&id);
        match self {
            Node::View {
                class,
                name,
                origin,
                properties,
            } => {
                let path = format!("view/{hex}");
                rec.log(
                    format!("{path}/ViewContents"),
                    &bp::ViewContents::new([bc::QueryExpression("$origin/**".into())]),
                )?;
                rec.log(
                    path.as_str(),
                    &bp::ViewBlueprint::new(bc::ViewClass((*class).into()))
                        .with_display_name(name.as_str())
                        .with_space_origin(origin.as_str()),
                )?;
                for (prop, batches) in properties {
                    rec.log_serialized_batches(
                        format!("{path}/{prop}"),
                        false,
                        batches.iter().cloned(),
                    )?;
                }
                Ok((path, id))
            }
            Node::Container {
                kind,
                children,
                shares,
            } => {
                let mut paths = Vec::new();
                for c in children {
                    paths.push(bc::IncludedContent(c.log(rec, next)?.0.into()));
                }
                let path = format!("container/{hex}");
                let mut arch = bp::ContainerBlueprint::new(*kind).with_contents(paths);
                if !shares.is_empty() {
                    arch = arch.with_col_shares(shares.iter().copied());
                }
                rec.log(path.as_str(), &arch)?;
                Ok((path, id))
            }
        }
    }
}

/// The canonical text form of a UUID (8-4-4-4-12 hex digits).
fn uuid_string(id: &datatypes::Uuid) -> String {
    let h: String = id.bytes.iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &h[..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..]
    )
}

/// Sends `root` as the recording's active and default blueprint.
pub(crate) fn send(
    rec: &Rec,
    path: &Path,
    app: &str,
    id: &str,
    root: &Node,
) -> Result<(), RecordingError> {
    let app = rerun::ApplicationId::try_new(app).map_err(|e| fail(path, e))?;
    let bp_rec = Rec::new(app, format!("{id}-blueprint"), true);
    bp_rec.set_time_sequence("blueprint", 0);
    let mut next = 0u128;
    let (_, root_id) = root.log(&bp_rec, &mut next).map_err(|e| fail(path, e))?;
    bp_rec
        .log(
            "viewport",
            &bp::ViewportBlueprint::new().with_root_container(bc::RootContainer(root_id)),
        )
        .map_err(|e| fail(path, e))?;
    // The blueprint and time panels collapsed: the views get the room, the
    // time panel keeps its play bar.
    bp_rec
        .log(
            "blueprint_panel",
            &bp::PanelBlueprint::new().with_state(bc::PanelState::Collapsed),
        )
        .map_err(|e| fail(path, e))?;
    bp_rec
        .log(
            "time_panel",
            &bp::TimePanelBlueprint::new().with_state(bc::PanelState::Collapsed),
        )
        .map_err(|e| fail(path, e))?;
    rec.set_blueprint(bp_rec);
    Ok(())
}

/// A scale of two significant digits as text (`2.9`, not `2.9000000000000004`).
pub fn two_digits(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    let digits = (1 - v.log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// The layout every run recording opens on: the states, the input, NEES (or
/// NIS), any adapted R and any IMM's mode probabilities stacked on the left; on the right the phase space
/// framed on the run (`phase_bounds`, in `units` of the two states), the plant with the estimators' colour
/// key (framed on `plant_bounds`), and the run's verdict and experiment file.
pub fn run_blueprint(
    exp: &Experiment,
    units: [f64; 2],
    phase_bounds: Option<[f64; 4]>,
    plant_bounds: Option<[f64; 4]>,
) -> Node {
    let l = exp.layout();
    let mut left: Vec<Node> = l
        .shown_states()
        .into_iter()
        .map(|k| {
            let s = &l.states[k];
            Node::time_series(
                format!("{} ({}), ±2σ", s.symbol, s.unit),
                format!("/{}", s.name),
            )
        })
        .collect();
    // A model file's readings of expressions of the state: one plot.
    if l.sensors.iter().any(|s| !s.direct) {
        left.push(Node::time_series(
            "readings of the state's expressions",
            "/readings",
        ));
    }
    for i in l.shown_inputs().into_iter().map(|k| &l.inputs[k]) {
        left.push(Node::time_series(
            format!("{} ({}): commanded (light), applied", i.name, i.unit),
            format!("/{}", i.name),
        ));
    }
    // A replayed log has no truth and so no NEES: its consistency view is NIS.
    left.push(if exp.is_replay() {
        Node::time_series("NIS (no truth in a log; grey: χ² 95 % bound)", "/nis")
    } else {
        Node::time_series("NEES (grey: χ² 95 % bound)", "/nees")
    });
    // Adaptive filters: the R they use now (Q is in runs.parquet).
    if exp.adapts_noise() {
        left.push(Node::time_series("adapted R", "/adapted"));
    }
    // Multiple-model filters: their mode probabilities.
    if exp.mode_count() > 0 {
        left.push(Node::time_series("IMM mode probabilities", "/imm"));
    }
    let (up, fo) = l.phase_states();
    let (up, fo) = (&l.states[up], &l.states[fo]);
    Node::horizontal(vec![
        Node::vertical(left),
        Node::vertical(vec![
            Node::spatial_2d(
                format!(
                    "phase, 2σ: {} → ×{} {}, {} ↓ ×{} {}",
                    up.symbol,
                    two_digits(units[0]),
                    up.unit,
                    fo.symbol,
                    two_digits(units[1]),
                    fo.unit
                ),
                "/phase",
                phase_bounds,
            ),
            Node::spatial_2d(l.plant, "/plant", plant_bounds),
            Node::tabs(vec![
                Node::text("this run", "/about/run"),
                Node::text("experiment file", "/about/experiment"),
                Node::text("resolved config", "/about/config"),
            ]),
        ]),
    ])
}

#[cfg(test)]
mod tests {
    use super::two_digits;

    #[test]
    fn scales_print_two_digits() {
        assert_eq!(two_digits(2.9000000000000004), "2.9");
        assert_eq!(two_digits(0.54), "0.54");
        assert_eq!(two_digits(12.0), "12");
        assert_eq!(two_digits(0.0071), "0.0071");
    }
}
