//! The joint map's layers as a person reads them (DESIGN.md "The model-driven map"):
//! `activity` (the reconstruction), `activity_upper95`, `count_rate` (the forward model: what
//! a detector at rest would read at each point), `cleared` (no activity above the detection
//! limit at 95%), and the exposure; as PNG and as a JSON grid, with a digest of the layers'
//! bits so that two robots' snapshots can be compared exactly.

use crate::export::{render, Frame, Overlay, Scale};
use crate::field::ActivityField;
use crate::joint::Reconstruction;
use crate::locate::FoundSource;
use crate::tracker::{Tracker, ATTRIBUTION_RADIUS_M};
use radsurf_math::grid::Grid;
use radsurf_math::polygon::ConvexPolygon;
use radsurf_math::{Calibration, Point};
use serde::Serialize;
use sha2::{Digest, Sha256};

/// A layer of the joint map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointLayer {
    /// The estimated activity, cps at 1 m.
    Activity,
    /// Its upper 95% credible bound.
    Upper95,
    /// The predicted count rate of the detector at rest, cps.
    CountRate,
    /// 1 where cleared (P(activity > limit) < 5%), 0 where not.
    Cleared,
    /// Exposure, s/m².
    Exposure,
}

impl JointLayer {
    /// Every layer.
    pub const ALL: [JointLayer; 5] = [
        JointLayer::Activity,
        JointLayer::Upper95,
        JointLayer::CountRate,
        JointLayer::Cleared,
        JointLayer::Exposure,
    ];

    /// File stem.
    pub fn name(self) -> &'static str {
        match self {
            JointLayer::Activity => "activity",
            JointLayer::Upper95 => "activity_upper95",
            JointLayer::CountRate => "count_rate",
            JointLayer::Cleared => "cleared",
            JointLayer::Exposure => "joint_exposure",
        }
    }

    /// The title its picture carries.
    pub fn title(self) -> &'static str {
        match self {
            JointLayer::Activity => "ACTIVITY (CPS AT 1 M)",
            JointLayer::Upper95 => "ACTIVITY, UPPER 95% BOUND (CPS AT 1 M)",
            JointLayer::CountRate => "PREDICTED COUNT RATE (CPS)",
            JointLayer::Cleared => "CLEARED AT THE DETECTION LIMIT (1 = YES)",
            JointLayer::Exposure => "EXPOSURE (S/M2) AND TRACKS",
        }
    }

    /// What the colour scale is and, where it helps, what the values mean.
    pub fn note(self) -> &'static str {
        match self {
            JointLayer::Activity | JointLayer::Upper95 => {
                "LOG SCALE FROM 0.1 CPS (EMPTY GROUND IS THE DARKEST) TO THE LARGEST VALUE"
            }
            JointLayer::CountRate => {
                "LOG SCALE FITTED TO THE VALUES: WHAT THE DETECTOR WOULD COUNT THERE, BACKGROUND INCLUDED"
            }
            JointLayer::Cleared => {
                "0 = NOT CLEARED, 0.5 = EXPLAINED BY A FOUND SOURCE, 1 = CLEARED (P(ABOVE THE LIMIT) UNDER 5%)"
            }
            JointLayer::Exposure => "LOG SCALE, 4 DECADES BELOW THE LARGEST, ONE COLOUR PER ROBOT",
        }
    }
}

/// The joint map's layers on its whole grid, row-major from the south-west cell, `None`
/// outside the region.
#[derive(Debug, Clone, Serialize)]
pub struct JointSnapshot {
    /// Scenario or swarm name.
    pub name: String,
    /// Lower-left corner of cell (0, 0).
    pub origin: [f64; 2],
    /// Cell side, metres.
    pub cell_size_m: f64,
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
    /// The detection limit the `cleared` layer uses, cps at 1 m.
    pub detection_limit_cps: f64,
    /// Fraction of the region's cells cleared or explained by a localised source.
    pub cleared_fraction: f64,
    /// Of those, the fraction explained by a localised source (within
    /// [`ATTRIBUTION_RADIUS_M`] of one) and not cleared by themselves.
    pub explained_fraction: f64,
    /// SHA-256 of every layer's values (as IEEE bits, row-major, layer by layer), hex.
    pub digest: String,
    /// `activity`.
    pub activity: Vec<Option<f64>>,
    /// `activity_upper95`.
    pub activity_upper95: Vec<Option<f64>>,
    /// `count_rate`.
    pub count_rate: Vec<Option<f64>>,
    /// `cleared`: 1 cleared, 0.5 explained by a localised source, 0 neither.
    pub cleared: Vec<Option<f64>>,
    /// Exposure.
    pub exposure: Vec<Option<f64>>,
}

impl JointSnapshot {
    /// The layers of `r` over `region`, cleared against `detection_limit` (the limit the
    /// reconstruction's `p_above` was computed for).
    ///
    /// `sources` are the positions of the sources found and localised to the target's
    /// standard deviations: cells within [`ATTRIBUTION_RADIUS_M`] of one are explained by it.
    ///
    /// The reconstruction's known point sources ([`Reconstruction::sources`]) are drawn
    /// into the cells that hold them (`activity` gains the source's activity, `upper95` its
    /// upper bound, activity + 1.645 sd) and counted at their exact positions in
    /// `count_rate`. Cells within [`ATTRIBUTION_RADIUS_M`] of one are never cleared by
    /// themselves (their posteriors hold the source fixed): explained when a localised
    /// source is near, else not cleared.
    pub fn new(
        name: &str,
        r: &Reconstruction,
        region: &ConvexPolygon,
        detection_limit: f64,
        sources: &[Point],
    ) -> Self {
        let r2 = ATTRIBUTION_RADIUS_M * ATTRIBUTION_RADIUS_M;
        let near = |q: Point| sources.iter().any(|p| (*p - q).norm_squared() <= r2);
        let near_known = |q: Point| {
            r.sources()
                .iter()
                .any(|s| (s.position - q).norm_squared() <= r2)
        };
        let mut explained_cells = 0usize;
        let g = *r.grid();
        let field = r.field();
        let n = g.len();
        let (mut activity, mut upper, mut rate, mut cleared, mut exposure) = (
            vec![None; n],
            vec![None; n],
            vec![None; n],
            vec![None; n],
            vec![None; n],
        );
        let (mut region_cells, mut cleared_cells) = (0usize, 0usize);
        g.for_each_span(region, None, |j, cols| {
            for i in cols {
                let k = j * g.nx() + i;
                region_cells += 1;
                rate[k] = Some(field.count_rate(g.center(i, j)));
                match r.cell(i, j) {
                    Some(c) => {
                        activity[k] = Some(c.activity);
                        upper[k] = Some(c.upper95);
                        let ok = c.p_above < 0.05 && !near_known(g.center(i, j));
                        let why = !ok && near(g.center(i, j));
                        cleared_cells += usize::from(ok || why);
                        explained_cells += usize::from(why);
                        cleared[k] = Some(if ok {
                            1.0
                        } else if why {
                            0.5
                        } else {
                            0.0
                        });
                        exposure[k] = Some(c.exposure);
                    }
                    None => {
                        // Beyond every record's reach: nothing is known.
                        activity[k] = Some(0.0);
                        upper[k] = Some(r.config().alpha_max);
                        cleared[k] = Some(0.0);
                        exposure[k] = Some(0.0);
                    }
                }
            }
        });
        for s in r.sources() {
            if let Some((i, j)) = g.cell_of(s.position) {
                let k = j * g.nx() + i;
                if let (Some(a), Some(u)) = (&mut activity[k], &mut upper[k]) {
                    *a += s.activity;
                    *u += s.activity + 1.645 * s.activity_sd.max(0.0);
                }
            }
        }
        Self::finish(
            name,
            &g,
            detection_limit,
            [activity, upper, rate, cleared, exposure],
            [region_cells, cleared_cells, explained_cells],
        )
    }

    /// The layers of a robot's incremental map ([`Tracker`]): the live picture, not the
    /// canonical one (two trackers that heard the same records in other orders differ in
    /// the last bits). `activity` and `activity_upper95` are the tracker's estimates and
    /// bounds, `count_rate` the forward model of its estimates read by detector `cal`,
    /// `cleared` 1 where cleared, 0.5 where explained by a localised found source, 0
    /// elsewhere (the tracker's own test, the one that ends a robot's work).
    pub fn from_tracker(name: &str, t: &mut Tracker, cal: Calibration) -> Self {
        LiveLayers::take(t, cal).finish(name)
    }

    /// The snapshot of `layers` (activity, upper bound, count rate, cleared, exposure) on
    /// grid `g`, with `counts` the region's cells, those cleared or explained, and those
    /// explained only; and the digest of the layers' bits.
    fn finish(
        name: &str,
        g: &Grid,
        detection_limit: f64,
        layers: [Vec<Option<f64>>; 5],
        counts: [usize; 3],
    ) -> Self {
        let mut h = Sha256::new();
        for layer in &layers {
            for v in layer.iter() {
                h.update(v.map_or(u64::MAX, f64::to_bits).to_le_bytes());
            }
        }
        let [activity, activity_upper95, count_rate, cleared, exposure] = layers;
        let [region_cells, cleared_cells, explained_cells] = counts;
        Self {
            name: name.to_string(),
            origin: [g.origin().x, g.origin().y],
            cell_size_m: g.cell(),
            nx: g.nx(),
            ny: g.ny(),
            detection_limit_cps: detection_limit,
            cleared_fraction: cleared_cells as f64 / region_cells.max(1) as f64,
            explained_fraction: explained_cells as f64 / region_cells.max(1) as f64,
            digest: h.finalize().iter().map(|b| format!("{b:02x}")).collect(),
            activity,
            activity_upper95,
            count_rate,
            cleared,
            exposure,
        }
    }

    /// The layers as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("snapshot serialises")
    }

    /// The values of `layer`, row-major from the south-west cell, `None` outside the region.
    pub fn values(&self, layer: JointLayer) -> &[Option<f64>] {
        match layer {
            JointLayer::Activity => &self.activity,
            JointLayer::Upper95 => &self.activity_upper95,
            JointLayer::CountRate => &self.count_rate,
            JointLayer::Cleared => &self.cleared,
            JointLayer::Exposure => &self.exposure,
        }
    }

    /// The colour scale `layer` is drawn on (fitted to its values, as its note says).
    pub fn scale(&self, layer: JointLayer) -> Scale {
        let vals = self.values(layer);
        let top = vals.iter().flatten().copied().fold(0.0, f64::max);
        match layer {
            JointLayer::Cleared => Scale::Linear(0.0, 1.0),
            // Activity from a tenth of a cps: ground that holds nothing is the darkest colour.
            JointLayer::Activity | JointLayer::Upper95 => Scale::Log(0.1, top.max(1.0)),
            JointLayer::CountRate => {
                let low = vals.iter().flatten().copied().fold(f64::INFINITY, f64::min);
                Scale::Log(low.clamp(1e-3, 1e6), top.max(low * 10.0))
            }
            JointLayer::Exposure => Scale::Log(top.max(1e-6) * 1e-4, top.max(1e-6)),
        }
    }

    /// A PNG image of `layer` with `overlay` and the found `sources`.
    pub fn png(&self, layer: JointLayer, overlay: &Overlay, sources: &[FoundSource]) -> Vec<u8> {
        let vals = self.values(layer);
        let scale = self.scale(layer);
        let frame = Frame {
            origin: self.origin,
            cell_size_m: self.cell_size_m,
            nx: self.nx,
            ny: self.ny,
        };
        let tracks = layer == JointLayer::Exposure;
        render(
            &frame,
            vals,
            scale,
            layer.title(),
            layer.note(),
            tracks,
            overlay,
            sources,
        )
    }
}

/// What [`JointSnapshot::from_tracker`] reads from a tracker, taken quickly (while the
/// tracker is borrowed, e.g. under a lock), and finished into a snapshot without it: the
/// count rate over every cell and the digest are the slow part on a large map.
#[derive(Debug, Clone)]
pub struct LiveLayers {
    /// The grid.
    grid: Grid,
    /// The detection limit the `cleared` layer used.
    detection_limit: f64,
    /// The tracker's estimates as a field, read by the scenario's detector.
    field: ActivityField,
    /// Activity, upper bound, cleared and exposure, `None` outside the region.
    layers: [Vec<Option<f64>>; 4],
    /// The region's cells, those cleared or explained, those explained only.
    counts: [usize; 3],
}

impl LiveLayers {
    /// Reads tracker `t` (its found sources brought up to date first).
    pub fn take(t: &mut Tracker, cal: Calibration) -> Self {
        let g = *t.grid();
        let n = g.len();
        let mut layers: [Vec<Option<f64>>; 4] = std::array::from_fn(|_| vec![None; n]);
        let (mut region_cells, mut cleared_cells, mut explained_cells) = (0usize, 0usize, 0usize);
        t.for_each_cell(|k, c| {
            region_cells += 1;
            let why = !c.cleared && c.explained;
            cleared_cells += usize::from(c.cleared || why);
            explained_cells += usize::from(why);
            let cleared = if c.cleared {
                1.0
            } else if why {
                0.5
            } else {
                0.0
            };
            for (layer, v) in layers
                .iter_mut()
                .zip([c.activity, c.upper95, cleared, c.exposure])
            {
                layer[k] = Some(v);
            }
        });
        Self {
            grid: g,
            detection_limit: t.config().detection_limit,
            field: ActivityField::new(g, t.activities(), cal, t.config().joint.reach_m),
            layers,
            counts: [region_cells, cleared_cells, explained_cells],
        }
    }

    /// The snapshot: the count rate at every cell of the region, and the digest.
    pub fn finish(self, name: &str) -> JointSnapshot {
        let g = self.grid;
        let [activity, upper, cleared, exposure] = self.layers;
        let rate: Vec<Option<f64>> = activity
            .iter()
            .enumerate()
            .map(|(k, a)| a.map(|_| self.field.count_rate(g.center(k % g.nx(), k / g.nx()))))
            .collect();
        JointSnapshot::finish(
            name,
            &g,
            self.detection_limit,
            [activity, upper, rate, cleared, exposure],
            self.counts,
        )
    }
}
