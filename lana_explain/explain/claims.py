"""The claim checker of reports (`lana_explain.metrics.claims`, re-exported here): every report's claims
with a verdict (true, false, unverifiable) and the evidence that decided it."""
from ..metrics.claims import *  # noqa: F401,F403
from ..metrics.claims import __all__  # noqa: F401
