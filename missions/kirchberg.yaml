# A real place: Kirchberg an der Iller (Germany) from OpenStreetMap (tests/data/osm, its provenance there).
# The world is the extract (sim.osm): its buildings, streets and house numbers. Home (the map's origin), the start
# (the home pad on a street) and the fence (its bounds) come from the extract when the file leaves them out.
# Map data © OpenStreetMap contributors, ODbL.
name: kirchberg
world: osm:../tests/data/osm/kirchberg.osm
destination: {address: 9 Goethestraße}
