from engage.bench import bench_update_paths, format_table


def test_bench_measures_every_path_with_ratios():
    rows = bench_update_paths(sizes=(30,), repeats=1)
    paths = {r.path for r in rows}
    assert {
        "GPyTorch rebuild",
        "BoTorch condition_on_observations",
        "exact incremental (engage)",
        "fast HSGP, 1 replicate (engage)",
    } <= paths
    assert all(r.seconds > 0 for r in rows)
    table = format_table(rows)
    assert table.count("\n") == len(paths) + 1 and "×" in table
