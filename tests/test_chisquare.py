"""The position filter's chi-square quantiles (onboard/daemon/chisquare.py) against SciPy's chi2.ppf."""

import math

import pytest
from scipy.stats import chi2

from onboard.daemon.chisquare import ChiSquareError, chi2_quantile

PROBABILITIES = (1e-6, 1e-3, 0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.95, 0.99, 0.999, 0.9999, 1 - 1e-6, 1 - 1e-9)


@pytest.mark.parametrize("dof", list(range(1, 13)) + [19, 30, 40])
def test_quantiles_match_scipy(dof):
    for p in PROBABILITIES:
        # SciPy's own gammaincinv is good to a few ulp; these agree to about 4e-15 relative.
        assert chi2_quantile(p, dof) == pytest.approx(chi2.ppf(p, dof), rel=1e-13, abs=0), (p, dof)


@pytest.mark.parametrize("dof", range(1, 7))
def test_the_filters_own_thresholds_are_scipys_to_a_few_ulp(dof):
    # NavigatorConfig.fix_p_value = 1e-3; dof = fresh beacons - 2 (five ICEX20 beacons: up to 3).
    ours, scipys = chi2_quantile(1 - 1e-3, dof), float(chi2.ppf(1 - 1e-3, dof))
    assert abs(ours - scipys) <= 4 * math.ulp(scipys), (ours, scipys)


def test_closed_forms():
    assert chi2_quantile(0.999, 2) == -2.0 * math.log(1.0 - 0.999)
    assert chi2_quantile(0.95, 1) == pytest.approx(1.959963984540054**2, rel=1e-15)


@pytest.mark.parametrize("p,dof,message", [(0.5, 0, "positive integer, got 0"), (0.5, 1.5, "got 1.5"),
                                           (0.5, True, "got True"), (0.0, 1, "(0, 1), got 0.0"),
                                           (1.0, 2, "got 1.0"), (math.nan, 3, "got nan")])
def test_outside_the_domain_is_a_typed_error_naming_the_value(p, dof, message):
    with pytest.raises(ChiSquareError, match=message.replace("(", r"\(").replace(")", r"\)")):
        chi2_quantile(p, dof)
