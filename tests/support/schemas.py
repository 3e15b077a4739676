"""Messages validated against JSON Schemas, each schema checked against its metaschema once.

``jsonschema.validate`` checks the schema itself before every message (most of its time on a
log of a few hundred messages); a :class:`SchemaChecker` keeps one validator per schema text
and raises the same ``ValidationError`` for a message the schema refuses."""

from __future__ import annotations

import json
from typing import Any

import jsonschema


class SchemaChecker:
    def __init__(self) -> None:
        self._validators: dict[str, jsonschema.protocols.Validator] = {}

    def validate(self, doc: Any, schema: dict[str, Any] | str | bytes) -> None:
        """Raise ``jsonschema.ValidationError`` unless ``doc`` satisfies ``schema`` (a schema,
        or its JSON text as a channel carries it); a schema that is not valid raises
        ``jsonschema.SchemaError`` the first time it is seen."""
        text = schema if isinstance(schema, str) else (
            schema.decode() if isinstance(schema, bytes) else json.dumps(schema, sort_keys=True))
        v = self._validators.get(text)
        if v is None:
            parsed = json.loads(text)
            cls = jsonschema.validators.validator_for(parsed)
            cls.check_schema(parsed)
            v = self._validators[text] = cls(parsed)
        v.validate(doc)
