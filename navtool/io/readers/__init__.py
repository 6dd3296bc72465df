"""Reading: every container and format navtool ingests (bulk payloads, then streams), and
the fused MCAP and reference files the report reads back."""
