"""An outside reader for tests/gis.rs: opens an N42 file with Sandia's SpecUtils (PyPI
SandiaSpecUtils) and prints what it read as one JSON object."""
import json
import sys

import SpecUtils

f = SpecUtils.SpecFile()
f.loadFile(sys.argv[1], SpecUtils.ParserType.N42_2012)
out = []
for m in f.measurements():
    t = m.startTime()
    out.append({
        "detector": m.detectorName(),
        "counts": m.gammaCountSum(),
        "real_time_s": m.realTime(),
        "start": t.isoformat() if t is not None else None,
        "gps": m.hasGpsInfo(),
        "lat": m.latitude(),
        "lon": m.longitude(),
    })
print(json.dumps({"measurements": out, "detectors": list(f.detectorNames()), "warnings": list(f.parseWarnings())}))
