//! Interaction ProMP inference and the anticipative executive. Not built yet: see issue 4.
