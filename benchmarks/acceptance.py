"""The tail the evaluation scripts share: print the acceptance checks, write the JSON, and the exit status."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional


def report(checks: list[tuple[str, bool]], json_path: Optional[str], payload: dict) -> int:
    """Print each (text, ok) as PASS / FAIL under '## Acceptance', write ``payload`` to ``json_path`` if given;
    0 when every check holds, else 1."""
    print("\n## Acceptance\n")
    for text, ok in checks:
        print(f"- {'PASS' if ok else 'FAIL'}: {text}")
    if json_path:
        Path(json_path).write_text(json.dumps(payload, indent=1))
    return 0 if all(ok for _, ok in checks) else 1
