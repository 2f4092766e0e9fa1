"""G-code in and out: jobs from real slicers (reader) and jobs exported as G-code (writer). Issue 9."""
