//! Ball flight model.
