"""The type stubs (_nmpc.pyi) name what the extension has: every class, function and member in
the stub exists in the module, and every public member of the module is in the stub."""
import ast
import pathlib

import nmpc
from nmpc import _nmpc

STUB = pathlib.Path(nmpc.__file__).with_name("_nmpc.pyi")


def stub_members():
    tree = ast.parse(STUB.read_text())
    top, classes = set(), {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            members = set()
            for item in node.body:
                if isinstance(item, ast.FunctionDef):
                    members.add(item.name)
                elif isinstance(item, ast.AnnAssign):
                    members.add(item.target.id)
            classes[node.name] = members
        elif isinstance(node, ast.FunctionDef):
            top.add(node.name)
        elif isinstance(node, ast.AnnAssign):
            top.add(node.target.id)
    return top, classes


def test_stub_matches_the_module():
    top, classes = stub_members()
    for name in top | set(classes):
        assert hasattr(_nmpc, name), name
    for cls, members in classes.items():
        real = getattr(_nmpc, cls)
        for m in members:
            assert hasattr(real, m), f"{cls}.{m}"
        public = {m for m in dir(real) if not m.startswith("_")}
        assert public <= members, f"{cls}: not in the stub: {sorted(public - members)}"
    public_functions = {n for n in dir(_nmpc) if not n.startswith("_") and callable(getattr(_nmpc, n))}
    assert public_functions <= top | set(classes), sorted(public_functions - top - set(classes))
