#!/usr/bin/env python3
"""Import circles between the files of src/ (the library crate; src/bin is a separate crate).

Reads every `crate::` and `super::` path outside comments and `#[cfg(test)] mod tests`,
resolves it to the file of the longest module prefix it names, and prints each strongly
connected component of more than one file with its edges. Prints nothing when there is no
circle. Usage: scripts/import-cycles.py [SRC]   (default src)
"""
import os,re,sys
root=sys.argv[1] if len(sys.argv)>1 else 'src'
files={}
for d,_,fs in os.walk(root):
    if os.path.relpath(d,root).split(os.sep)[0]=='bin': continue
    for f in fs:
        if f.endswith('.rs'):
            p=os.path.join(d,f); files[os.path.relpath(p,root)]=open(p).read()
def modpath(rel):
    parts=rel[:-3].split('/')
    if parts[-1] in ('mod','lib','main'): parts=parts[:-1]
    return parts
mods={tuple(modpath(r)):r for r in files}
def resolve(path):
    # longest prefix that is a module file
    for i in range(len(path),0,-1):
        if tuple(path[:i]) in mods: return mods[tuple(path[:i])]
    return None
edges={r:set() for r in files}
for r,src in files.items():
    me=modpath(r)
    # strip tests modules
    src=re.split(r'#\[cfg\(test\)\]\s*mod tests',src)[0]
    src=re.sub(r'//[^\n]*','',src)
    for m in re.finditer(r'\b(crate|super)::((?:[A-Za-z_][A-Za-z0-9_]*::)*)(\{[^;]*?\}|[A-Za-z_][A-Za-z0-9_]*)',src):
        kind,prefix,last=m.group(1),m.group(2),m.group(3)
        segs=[s for s in prefix.split('::') if s]
        base = [] if kind=='crate' else (me[:-1] if not r.endswith('mod.rs') else me[:-1])
        if kind=='super':
            base = me[:-1]
        items=[last] if not last.startswith('{') else [x.strip().split('::')[0] for x in last[1:-1].split(',') if x.strip()]
        for it in items:
            t=resolve(base+segs+[it]) 
            if t and t!=r: edges[r].add(t)
# tarjan
idx={};low={};st=[];on=set();sccs=[];c=[0]
sys.setrecursionlimit(10000)
def sc(v):
    idx[v]=low[v]=c[0];c[0]+=1;st.append(v);on.add(v)
    for w in edges[v]:
        if w not in idx: sc(w);low[v]=min(low[v],low[w])
        elif w in on: low[v]=min(low[v],idx[w])
    if low[v]==idx[v]:
        comp=[]
        while True:
            w=st.pop();on.discard(w);comp.append(w)
            if w==v:break
        if len(comp)>1: sccs.append(comp)
for v in edges:
    if v not in idx: sc(v)
for comp in sorted(sccs,key=len,reverse=True):
    print(len(comp),sorted(comp))
    for a in sorted(comp):
        print('   ',a,'->',sorted(e for e in edges[a] if e in comp))
