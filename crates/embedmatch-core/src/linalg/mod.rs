//! Small dense linear algebra, written once for the crates that need it: 3×3
//! matrices and rotations for the camera geometry ([`mat3`]), and row-major
//! `n×n` matrices with the symmetric eigen-solvers that learning a season
//! projection and fitting a PCA basis rely on ([`square`], [`symmetric`]).
//!
//! The matrices in question are small (3×3 up to a few hundred square) and the
//! results must be reproducible bit for bit, so these are plain loops in a fixed
//! order rather than a BLAS: the same inputs give the same bits on every machine
//! and thread count.

pub mod mat3;
pub mod square;
pub mod symmetric;
