"""bench-peer's side-by-side table: every cell stays in its own column, however wide."""
import importlib.util
import sys

from conftest import REPO


def _bench_peer():
    if str(REPO / "bench") not in sys.path:   # the bench scripts import their siblings (population.py)
        sys.path.insert(0, str(REPO / "bench"))
    spec = importlib.util.spec_from_file_location("bench_peer", REPO / "bench" / "bench_peer.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _result(folded_percent: float, mean: float) -> dict:
    side = {"folded_fraction": folded_percent / 100}
    return {"template_vertices": 12500, "n_registered": 3,
            "all": {"mean": mean, "median": mean, "p95": 2 * mean, "max": 3 * mean},
            "regions": {}, "seconds_per_scan_wall": 1.0, "seconds_per_scan_each": 1.0, "cpu_seconds_per_scan": 1.0,
            "shape_key_artifacts": {"per_pc": [{"plus": side, "minus": side}] * 5,
                                    "folded_fraction": folded_percent / 100, "roughness_deg": 1.0,
                                    "worst_pc": 1, "mean_shape_roughness_deg": 1.0}}


def test_wide_cells_do_not_run_into_their_neighbours():
    bench_peer = _bench_peer()
    # a paper-mode model folds double-digit percentages: "16.546/20.694" is wider than 13 columns' room
    res = {"ours default": _result(0.016, 8.97), "ours paper": _result(16.546, 1497.45), "sumner": _result(0.0, 10.34)}
    lines = bench_peer.print_table(res)
    header = lines[0].split()
    assert header == ["ours", "default", "ours", "paper", "sumner"]
    pc1 = next(line for line in lines if line.startswith("PC1 folded"))
    assert pc1.split()[-3:] == ["0.016/0.016", "16.546/16.546", "0.000/0.000"]
    largest = next(line for line in lines if line.startswith("error max"))
    assert largest.split()[-3:] == ["26.91", "4492.35", "31.02"]
    # right-aligned under their method's name: every row is as long as the header
    assert len({len(line) for line in lines}) == 1
    # a region no method reported is a dash, not an error
    assert next(line for line in lines if line.startswith("  torso")).split()[-3:] == ["-", "-", "-"]
