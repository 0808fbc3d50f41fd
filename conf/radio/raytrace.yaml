# Ray tracing with Sionna RT only: an error (naming what to install) if it cannot run.
channel: raytrace
