//! The `.emf` and region seeds of `tools/fuzz.sh`: a small f16 region of two
//! tiles with a hole, written into `$EMBEDMATCH_FUZZ_SEEDS`.

use crate::field_common::{cell_vector, grid, meta};
use embedmatch_core::field::{write_region, Region, StorageDtype};

#[test]
#[ignore = "writes the fuzzing seeds; run by tools/fuzz.sh with EMBEDMATCH_FUZZ_SEEDS=DIR"]
fn writes_fuzz_seed_region() {
    let dir = std::path::PathBuf::from(std::env::var_os("EMBEDMATCH_FUZZ_SEEDS").expect("DIR"));
    let m = meta(grid(6, 10, 8), StorageDtype::F16, 2);
    let cell = |row: usize, col: usize, out: &mut [f32]| {
        cell_vector(row, col, out);
        (row, col) != (2, 3)
    };
    write_region(&dir, &m, 5, |_, _| true, cell, &|_| {}).unwrap();
    // What the seeds are: a region that opens and verifies.
    Region::open(&dir).unwrap().verify().unwrap();
}
