"""Multi-station lines: one measurement station, the shape carried down the line, the
placement re-found at each downstream station (docs/lines.md)."""
