"""The shipper alone (what `deepspatial events ship` runs, without the CLI's config imports), for the kill
tests: argv = database URL, event log, recordings URL, robot, batch rows. Exit 0 after one complete pass."""
import logging
import sys

from fleet.shipper import Shipper

logging.basicConfig(level=logging.WARNING, format="fleet_ship: %(message)s")
db, log, recordings, robot, batch = sys.argv[1:6]
shipper = Shipper(db, log, recordings, robot, batch_rows=int(batch)).open()
try:
    print(shipper.run(follow=False), flush=True)
finally:
    shipper.close()
