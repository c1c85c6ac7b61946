"""Files: plan files (:mod:`jaxmanip.io.planfile`, DESIGN section 6) and the atomic writes and
JSON lines every output goes through (:mod:`jaxmanip.io.files`). Host-side."""
