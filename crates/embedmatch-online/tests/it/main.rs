//! Integration tests of embedmatch-online: one binary, one module per area.

#[path = "../../../../tests/support/inputs.rs"]
mod inputs;
#[path = "../../../../tests/support/prep_common.rs"]
mod prep_common;

mod mavlink_link;
mod prep_region;
mod prep_shard;
mod prep_wildnav;
mod slam_io;
