"""The C99 single-precision core (sources, generated headers, PIL driver); see docs/porting.md."""
