//! Integration tests of embedmatch-core: one binary, one module per area.

#[path = "../../../../tests/support/field_common.rs"]
mod field_common;
#[path = "../../../../tests/support/inputs.rs"]
mod inputs;

mod camera_props;
mod camera_roundtrip;
mod field_crash;
mod field_hostile;
mod field_properties;
mod field_roundtrip;
mod fuzz_replay;
mod fuzz_seeds;
mod geo_corrupt;
mod geo_crs;
mod geo_gdal_differential;
mod geo_gdal_parity;
mod geo_memory;
mod geo_mosaic;
mod geo_raster;
mod geo_wildnav;
mod geotiff_fixtures;
mod region_large;
