//! What every aip service needs (zenoh session, typed pub/sub, clock, shutdown). Not built yet: see issue 4.
