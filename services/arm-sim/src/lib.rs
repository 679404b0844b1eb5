//! The simulated cell in rapier. Not built yet: see issue 3.
