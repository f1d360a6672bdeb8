#!/usr/bin/env python3
"""The library's module graph, measured (docs/architecture.md, "Direction").

Prints, for each top-level module of crates/etfc/src, the top-level modules its
code names through `crate::` paths (comments and unit-test modules excluded),
then the cycles (strongly connected components with more than one module).

    python3 .ci/modgraph.py [crates/etfc/src]

Not part of CI: a report.
"""
import os
import re
import sys


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else 'crates/etfc/src'
    edges = {}
    for dp, _, fs in os.walk(root):
        for f in fs:
            if not f.endswith('.rs'):
                continue
            p = os.path.join(dp, f)
            parts = os.path.relpath(p, root)[:-3].split('/')
            if parts[-1] in ('mod', 'lib'):
                parts = parts[:-1]
            top = parts[0] if parts else 'lib'
            text = open(p, encoding='utf-8').read()
            cut = text.find('#[cfg(test)]\nmod tests')
            if cut >= 0:
                text = text[:cut]
            text = '\n'.join(l.split('//')[0] for l in text.split('\n'))
            for m in re.finditer(r'\bcrate::([a-z_]+)', text):
                if m.group(1) != top:
                    edges.setdefault(top, set()).add(m.group(1))
    for k in sorted(edges):
        print(f"{k} -> {' '.join(sorted(edges[k]))}")
    # Tarjan's strongly connected components.
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            comps.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    cycles = [c for c in comps if len(c) > 1]
    print('cycles:', '; '.join(' '.join(c) for c in cycles) if cycles else 'none')


if __name__ == '__main__':
    main()
