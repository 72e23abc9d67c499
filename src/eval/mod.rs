//! Evaluation: grounding BEV mIoU, open-loop planning (L2 / collision /
//! intersection), DriveLM language metrics, and a score per SA-QA task.
//! Every metric follows the book's Evaluation chapter (`docs/src/evaluation.md`);
//! the fixed values there are tests.

pub mod baseline;
pub mod e2e_planning;
pub mod grounding;
pub mod horizons;
pub mod input;
pub mod language;
pub mod parse;
pub mod planning;
pub mod qa;
/// The BEV rasters of the planning metrics (public for the cross-checks).
#[doc(hidden)]
pub mod raster;
mod yes_no;
