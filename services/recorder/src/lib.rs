//! Records aip/** into MCAP and replays it. Not built yet: see issue 4.
