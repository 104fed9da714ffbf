"""The reports wing: pages of docs/ are rendered here, from the stored JSON their runs wrote, by pure
functions (no clock, no git, no measurement); ``benchmarks.pages`` lists each page with its data."""
