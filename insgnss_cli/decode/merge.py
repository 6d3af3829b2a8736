"""Tables of several decoded files joined into one trial group (``convert`` of many files, a base
station's ephemerides added to the rover's)."""

from __future__ import annotations

import numpy as np

from insgnss_cli.schema import Group


def merge_ephemerides(a: Group, b: Group) -> Group:
    """Rows of two ephemeris tables, one per (system, satellite, reference time)."""
    cols = {k: np.concatenate([a[k], b[k]]) for k in a.columns if k in b.columns}
    t_key = "t_oe" if "t_oe" in cols else "t_b"
    sys_col = cols.get("system", np.zeros(len(cols["prn"]), dtype=np.uint8))
    keys = np.rec.fromarrays([sys_col, cols["prn"], cols[t_key]])
    _, first = np.unique(keys, return_index=True)
    first = np.sort(first)
    return Group(a.name, {k: v[first] for k, v in cols.items()}, {**b.attrs, **a.attrs})
