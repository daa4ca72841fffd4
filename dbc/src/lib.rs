//! The bench CAN database (`hil.dbc`) and a runtime DBC codec.
//!
//! Not implemented yet: this crate is reserved for issue C (runtime DBC
//! codec with E2E protection). It exists now so the workspace layout is set.
#![deny(missing_docs)]
