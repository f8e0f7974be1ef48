"""search_orders.py on a real trace: the realizable searcher tries the options in its order, up
to the object's."""
import os
import subprocess

from conftest import BUILD, needs

from critiq_retry import search_orders


@needs("evaluate")
def test_the_searcher_tries_its_order_up_to_the_object(tmp_path, capsys):
    trace = tmp_path / "trace"
    subprocess.run([os.path.join(BUILD, "evaluate"), "--task", "coin", "--policy", "searcher:2,0,1", "--episodes", "12",
                    "--seed", "5", "--trace", str(trace), "--trace-episodes", "12"], check=True, capture_output=True)
    rows = search_orders.episode_orders(str(trace), 3)
    assert len(rows) == 12
    assert {c for c, _, _, _ in rows} == {0, 1, 2}  # every option holds the object in some episode
    for context, order, success, stalled in rows:
        assert success and not stalled
        assert order == (2, 0, 1)[:(2, 0, 1).index(context)]
    search_orders.main([str(trace), "3"])
    assert "12 episodes, 0 failures" in capsys.readouterr().out
