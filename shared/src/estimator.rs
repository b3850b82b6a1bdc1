//! Leader-state estimators (stub: being written).
