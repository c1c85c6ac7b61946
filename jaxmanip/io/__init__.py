"""Files: the typed plan (:mod:`jaxmanip.io.plan`), plan files (:mod:`jaxmanip.io.planfile`,
docs/design.md "Plan files") and the atomic writes every output goes through
(:mod:`jaxmanip.io.files`). Host-side."""
