"""The reports wing: every generated page is rendered here, from stored JSON, by pure functions."""
