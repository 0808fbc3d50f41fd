# The neutral city for the second experiment's M_G: features averaged over the real cities of its
# library (munich, etoile, san_francisco, kirchberg_osm), generated like the twins.
name: real_average
source: builtin
