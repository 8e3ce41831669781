//! Integration tests of embedmatch-sim: one binary, one module per area.

#[path = "../../../../tests/support/inputs.rs"]
mod inputs;
#[path = "../../../../tests/support/online_common.rs"]
mod online_common;
#[path = "../../../../tests/support/prep_common.rs"]
mod prep_common;
#[path = "../../../../tests/support/scene_align.rs"]
mod scene_align;

mod embed_match_regression;
mod field_seams;
mod online_align;
mod online_stream;
mod prep_scene;
mod scene_appearance;
mod scene_camera;
mod scene_geotiff;
mod season_projection;
mod slam_loop;
mod slam_phase;
