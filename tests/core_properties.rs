//! Core property tests.
