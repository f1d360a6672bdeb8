#!/usr/bin/env python3
"""The size rule of docs/architecture.md ("Working rules"), measured.

Lists every function over 80 lines and every file over 800 lines under the
given directories (default: the three crates' src/), with whether a reason is
written at its top: a "Size:" line (or "Over 80 lines" / "over 800 lines") in
the comments right above the function, or in the first 60 lines of the file.

    python3 .ci/sizes.py            # all
    python3 .ci/sizes.py --missing  # only those without a reason

A function's length runs from its `fn` line to its closing brace (comments and
string literals are skipped when matching braces). Not part of CI: a report.
"""
import os
import re
import sys

FN = re.compile(
    r'^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?(extern\s+"C"\s+)?fn\s+(\w+)')
REASON = re.compile(r'Size:|[Oo]ver 80 lines|[Oo]ver\s*$|[Oo]ver 800 lines|\(Over')


def code_only(lines):
    """The lines with comments, string and char literals blanked."""
    out, block, string, raw = [], False, False, None
    for line in lines:
        kept, i, n = [], 0, len(line)
        while i < n:
            if block:
                j = line.find('*/', i)
                if j < 0:
                    break
                block, i = False, j + 2
            elif string:
                if line[i] == '\\':
                    i += 2
                    continue
                if line[i] == '"':
                    string = False
                i += 1
            elif raw is not None:
                j = line.find('"' + '#' * raw, i)
                if j < 0:
                    break
                i, raw = j + 1 + raw, None
            elif line.startswith('//', i):
                break
            elif line.startswith('/*', i):
                block, i = True, i + 2
            else:
                m = re.match(r'r(#*)"', line[i:])
                if m and (i == 0 or not (line[i - 1].isalnum() or line[i - 1] == '_')):
                    raw, i = len(m.group(1)), i + len(m.group(0))
                    continue
                if line[i] == '"':
                    string, i = True, i + 1
                    continue
                if line[i] == "'":
                    m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", line[i:])
                    if m:
                        i += len(m.group(0))
                        continue
                kept.append(line[i])
                i += 1
        out.append(''.join(kept))
    return out


def functions(lines):
    clean = code_only(lines)
    for i, l in enumerate(clean):
        m = FN.match(l)
        if not m:
            continue
        depth, started = 0, False
        for j in range(i, len(clean)):
            s = clean[j]
            if not started and ';' in s and '{' not in s:
                break
            for ch in s:
                if ch == '{':
                    depth, started = depth + 1, True
                elif ch == '}':
                    depth -= 1
            if started and depth == 0:
                yield m.group(7), i, j - i + 1
                break


def reason_above(lines, i):
    k, above = i - 1, []
    while k >= 0 and lines[k].strip().startswith(('//', '#[')):
        above.append(lines[k])
        k -= 1
    return any(REASON.search(x) for x in above + lines[i:i + 4])


def main():
    args = [a for a in sys.argv[1:] if not a.startswith('--')]
    missing = '--missing' in sys.argv
    roots = args or ['crates/etfc/src', 'crates/etfc-cli/src', 'crates/etfc-py/src']
    rows = []
    for root in roots:
        for dp, _, fs in os.walk(root):
            for f in sorted(fs):
                if not f.endswith('.rs'):
                    continue
                p = os.path.join(dp, f)
                lines = open(p, encoding='utf-8').read().split('\n')
                if len(lines) > 800:
                    ok = any(REASON.search(x) for x in lines[:60])
                    rows.append((len(lines), p, 'file', ok))
                for name, i, n in functions(lines):
                    if n > 80:
                        rows.append((n, f'{p}:{i + 1}', name, reason_above(lines, i)))
    for n, where, what, ok in sorted(rows, reverse=True):
        if ok and missing:
            continue
        print(f"{n:5d}  {'reason' if ok else 'NO REASON':9s}  {where}  {what}")


if __name__ == '__main__':
    main()
