"""The protocol's OpenAPI document, protocol/openapi.yaml, as /v1/openapi.json serves it.

env_server/openapi.yaml is a link to that file: an editable install reads it in place, a
built one (a wheel, the image) carries a copy as package data. There is no other copy.
"""

from __future__ import annotations

from importlib import resources

import orjson
import yaml

RESOURCE = "openapi.yaml"


def document_json() -> bytes:
    """The document as JSON bytes; FileNotFoundError if this install was built without it."""
    text = resources.files(__package__).joinpath(RESOURCE).read_text(encoding="utf-8")
    return orjson.dumps(yaml.safe_load(text))
