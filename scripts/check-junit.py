#!/usr/bin/env python3
"""Validates JUnit XML files against the schema of Jenkins' xUnit plugin (scripts/junit/).

Usage: check-junit.py FILE...

Prints each file's verdict and the schema's complaints; exits 1 when a file is invalid or holds
no test case (an empty report would pass the schema and hide a broken writer).
"""

import sys
from pathlib import Path

import xmlschema

SCHEMA = Path(__file__).resolve().parent / "junit" / "junit-10.xsd"


def check(schema, path):
    """True when `path` conforms to the schema and has at least one test case."""
    errors = list(schema.iter_errors(str(path)))
    for error in errors:
        print(f"{path}: {error.reason} (at {error.path})", file=sys.stderr)
    if errors:
        return False
    cases = schema.to_dict(str(path)).get("testsuite", [])
    count = sum(len(suite.get("testcase", [])) for suite in cases)
    if count == 0:
        print(f"{path}: valid, but no test case in it", file=sys.stderr)
        return False
    print(f"{path}: valid JUnit ({len(cases)} suites, {count} test cases)")
    return True


def main(paths):
    if not paths:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    schema = xmlschema.XMLSchema(str(SCHEMA))
    results = [check(schema, Path(p)) for p in paths]
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
