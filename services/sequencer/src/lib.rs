//! Sequence prediction service (lookup table, eq. 1). Not built yet: see issue 4.
