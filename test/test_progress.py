"""Progress on stderr: percentage lines off a terminal, a line for every long stage."""

import io

from dftc_ros.progress import Progress


def test_plain_stream_gets_percentage_lines_and_long_stages():
    out = io.StringIO()
    progress = Progress('tree x', stream=out, quiet_s=0.0)
    progress(0.0, 'sampling')
    progress(0.01, 'sampling')         # same tenth, same stage: no line
    progress(0.02, 'voronoi')          # new stage after >= quiet_s: a line
    progress(0.55, 'level 3')
    total = progress.done('512 spheres')
    lines = out.getvalue().splitlines()
    assert lines[0].startswith('tree x:   0.0% sampling')
    assert any('voronoi' in line for line in lines)
    assert any('55.0% level 3' in line for line in lines)
    assert lines[-1].startswith('tree x: 512 spheres in')
    assert [name for name, _ in progress.stages] == ['sampling', 'voronoi', 'level 3']
    assert total >= 0.0


def test_short_stages_stay_quiet_and_disabled_prints_nothing():
    out = io.StringIO()
    progress = Progress('p', stream=out, quiet_s=60.0)
    progress(0.0, 'a')
    progress(0.01, 'b')                # stage changed, but 'a' was short: no line
    assert len(out.getvalue().splitlines()) == 1
    silent = io.StringIO()
    quiet = Progress('p', stream=silent, enabled=False)
    quiet(0.5, 'x')
    quiet.done()
    assert silent.getvalue() == ''
