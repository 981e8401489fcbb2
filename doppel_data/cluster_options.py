"""Where a stage that can spread its work runs it: this machine or a Ray cluster, declared
once (light: the CLI reads them for its help); a stage gives ``executor`` its own help with
:func:`doppel_data.config.option_like`. :mod:`doppel_data.executors` starts what they name."""

from __future__ import annotations

from dataclasses import dataclass

from doppel_data.config import option


@dataclass(kw_only=True)
class ClusterOptions:
    """local or ray, and the cluster's address; neither changes what a stage writes."""

    executor: str = option(
        "local", choices=("local", "ray"), key=False, help="local (this machine) or ray."
    )
    address: str | None = option(
        None, key=False, help="Ray cluster address (default: start a local one)."
    )
