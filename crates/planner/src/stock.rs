//! Loading, validating and generating stone stocks.
