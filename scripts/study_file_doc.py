"""Prints the key tables of docs/study_file.md from the study file's own table (SPEC), so the
document cannot drift from the reader: python scripts/study_file_doc.py > /tmp/keys.md, then
paste between the markers. tests/python/test_study_doc.py checks that the document holds them.
"""
from dercoord.study_file import SPEC


def _default(value) -> str:
    if value is None or value == "":
        return "—"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, float):
        return f"`{value:.6g}`"
    return f"`{value}`"


def key_tables() -> str:
    out = []
    for section, keys in SPEC.items():
        out.append(f"### `[{section}]`" if section else "### top level")
        out.append("")
        out.append("| key | type | unit | default | meaning |")
        out.append("|---|---|---|---|---|")
        for name, key in keys.items():
            default = _default(key.default)
            meaning = key.doc
            if key.choices:
                meaning += f" ({', '.join(key.choices)})"
            out.append(f"| `{name}` | {key.kind} | {key.unit} | {default} | {meaning} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(key_tables())
