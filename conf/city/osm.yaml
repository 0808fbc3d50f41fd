# Your own OpenStreetMap extract (.osm or .osm.bz2, read offline):
#   python -m uav_tl.train +strategy=scratch city=osm city.osm_file=<path/to/district.osm>
# The name comes from the file (west-oakland.osm -> west_oakland); the UAV altitude (20 m over the
# tallest building), the number of stations (the paper's station density) and the launch and target
# areas (south-west and north-east corners) come from the map. Override any of them:
#   city.name=oakland city.altitude=60 city.n_stations=4 city.launch_area={cx:..,cy:..,width:..,height:..}
# `python -m uav_tl.cities show <file>` prints what the import found before a run.
name: ${osm_name:${.osm_file}}
source: osm
osm_file: ???
