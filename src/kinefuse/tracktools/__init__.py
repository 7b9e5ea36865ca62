"""Offline tooling around the tracker (`kinefuse.track`, the runtime a robot program imports): calibrating a
checkpoint's confidence (`calibrate`, `kinefuse calibrate`), measuring it (`measure`, `kinefuse measure`), the
demo and offline tracking of recorded episodes (`demo`, `offline`, `kinefuse demo` / `kinefuse track`), the
tracker's benchmark (`bench`, `kinefuse bench track`), AprilTag ground truth (`apriltag`) and the proxy
metrics of an episode without ground truth (`proxy`). Nothing in `kinefuse.track` imports this package."""
