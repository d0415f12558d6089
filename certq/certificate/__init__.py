"""Stage 8, the certificate: certify() runs the pipeline, and each guarantee is computed here:
epsilon (a posteriori and a priori), the LMI stability condition, the worst-case steps to the
goal, the Lipschitz constants they need.

Uses: every stage above. The figures (certq.certificate.plots) are imported on use: they need
matplotlib.
"""

from certq.certificate.apriori import (eps_apriori, eps_corrected, paper_bound, successor_spread,
                                       value_lipschitz)
from certq.certificate.discretization import Discretization, select_discretization
from certq.certificate.lipschitz import lipschitz_constants
from certq.certificate.pipeline import DEFAULT_CELLS, certify, default_cells, default_input_values
from certq.certificate.reach import reach_steps, region_cells, region_steps
from certq.certificate.report import Certificate
from certq.certificate.stability import (LmiResult, lipschitz_recursion, paper_eq37_matrix,
                                         recursion_limit, recursion_matrix, solve_lmi)

__all__ = ["DEFAULT_CELLS", "Certificate", "Discretization", "LmiResult", "certify",
           "default_cells", "default_input_values", "eps_apriori", "eps_corrected",
           "lipschitz_constants", "lipschitz_recursion", "paper_bound", "paper_eq37_matrix",
           "reach_steps", "recursion_limit", "recursion_matrix", "region_cells", "region_steps",
           "select_discretization", "solve_lmi", "successor_spread", "value_lipschitz"]
