//! A field opened for alignment, with the identity of the embedder that made it
//! and its map CRS.

use super::OnlineError;
use embedmatch_core::field::{EmbeddingField, FieldMetadata, MmapField, Region};
use embedmatch_core::geo::Crs;
use embedmatch_embed::EmbedderIdentity;
use std::path::Path;

/// CRS name of fields in local metres (synthetic fields): no lat/lon conversion.
pub const LOCAL_CRS: &str = embedmatch_core::field::LOCAL_CRS_NAME;

pub struct LoadedField {
    field: Box<dyn EmbeddingField>,
    identity: EmbedderIdentity,
    crs: Option<Crs>,
    source_gsd_m: Option<f64>,
}

impl LoadedField {
    /// Opens a region directory or a single `.emf` file.
    pub fn open(path: &Path) -> Result<LoadedField, OnlineError> {
        let (field, identity, gsd): (Box<dyn EmbeddingField>, EmbedderIdentity, _) =
            if path.is_dir() {
                let region = Region::open(path)?;
                let id = region.manifest().embedder.clone();
                // Every tile records the same prep settings; the first one read
                // tells them (opening one tile, not the region's thousands).
                let gsd = match region.tiles().next() {
                    Some((_, tile)) => source_gsd_m(tile?.metadata()),
                    None => None,
                };
                (Box::new(region), id, gsd)
            } else {
                let file = MmapField::open(path)?;
                let id = file.metadata().embedder.clone();
                let gsd = source_gsd_m(file.metadata());
                (Box::new(file), id, gsd)
            };
        let mut loaded = Self::from_parts(field, identity)?;
        loaded.source_gsd_m = gsd;
        Ok(loaded)
    }

    /// A field already in memory (tests, tools) with the identity of its vectors.
    pub fn from_parts(
        field: Box<dyn EmbeddingField>,
        identity: EmbedderIdentity,
    ) -> Result<LoadedField, OnlineError> {
        if identity.dims != field.dims() {
            return Err(OnlineError::EmbedderMismatch {
                what: "vector length",
                field: format!("{} dims stored", field.dims()),
                loaded: format!("{} records {} dims", identity.name, identity.dims),
            });
        }
        let name = field.grid().crs.trim();
        let crs = if name.eq_ignore_ascii_case(LOCAL_CRS) {
            None
        } else {
            Some(Crs::parse(name)?)
        };
        Ok(LoadedField {
            field,
            identity,
            crs,
            source_gsd_m: None,
        })
    }

    /// The GSD the map was rendered at for embedding, as the prep recorded it.
    /// A per-window model resizes every window to its input, so a frame
    /// rectified at this GSD shows each window at the map's resolution.
    pub fn source_gsd_m(&self) -> Option<f64> {
        self.source_gsd_m
    }

    pub fn field(&self) -> &dyn EmbeddingField {
        self.field.as_ref()
    }

    pub fn identity(&self) -> &EmbedderIdentity {
        &self.identity
    }

    /// `None` for fields in local metres.
    pub fn crs(&self) -> Option<&Crs> {
        self.crs.as_ref()
    }

    /// The CRS as the field names it (`EPSG:32634`, `LOCAL`).
    pub fn crs_name(&self) -> &str {
        &self.field.grid().crs
    }
}

fn source_gsd_m(meta: &FieldMetadata) -> Option<f64> {
    let gsd = meta.provenance.as_ref()?.settings.get("gsd_m")?.as_f64()?;
    (gsd.is_finite() && gsd > 0.0).then_some(gsd)
}
