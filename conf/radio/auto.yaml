# The shipped or cached ray-traced map; else ray tracing (Sionna RT); else the analytic 3GPP
# air-to-ground channel, with a warning and "fallback" recorded in the map's provenance.
channel: auto
