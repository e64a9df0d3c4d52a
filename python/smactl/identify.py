"""The identification API, `from smactl import identify as idf` (docs/identification.md): a
stable name for `smactl.model.identify`, where the code lives, one module per part (its doc
lists them). Re-exports only: the names of the package's `__all__`, the one list of the API.
"""

from smactl.model.identify import *  # noqa: F403
from smactl.model.identify import __all__ as __all__
