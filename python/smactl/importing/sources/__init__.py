"""The readers of `smactl import`, one module per format, each giving back numbers by name
(`columns`: `Column`, `Samples` and the errors' shared wording):

- `delimited`: CSV / TSV (optionally gzip-compressed), the standard library's csv module.
- `matlab`: `.mat` v5 with scipy, v7.3 with h5py (the `mat73` extra, imported only then).
- `parquet`: Parquet with pyarrow (the `parquet` extra, imported only then).
- `mcapfile`: MCAP files of other tools, json messages: a topic and a field path per channel.

They know nothing of the mapping (`smactl.importing.build` asks them for names).
"""

from smactl.importing.sources.columns import Column, Samples, paired
from smactl.importing.sources.delimited import TextFormat, read_delimited
from smactl.importing.sources.matlab import read_mat
from smactl.importing.sources.mcapfile import FieldRequest, read_mcap
from smactl.importing.sources.parquet import read_parquet

__all__ = [
    "Column",
    "FieldRequest",
    "Samples",
    "TextFormat",
    "paired",
    "read_delimited",
    "read_mat",
    "read_mcap",
    "read_parquet",
]
