// OMPL's control SST and control RRT on a kinorrt double-integrator problem, in C++ as OMPL
// users write them (system OMPL 1.5, libompl-dev). Built and driven by kinorrt/bench/ompl_cpp.py (this file: kinorrt/bench/cppsrc/ompl_peer.cpp).
//
// Protocol: the problem comes in on stdin as lines "key v1 v2 ..." (numbers; see read_input
// below and ompl_cpp.problem_text); the answer goes out on stdout as JSON lines:
//   {"event":"improved","t":s,"cost":c}            SST found a cheaper solution
//   {"event":"solution","t":s,"exact":1,"cost":c,"states":[[..]],"controls":[[..]],"durations":[..]}
//        (SST: each improved solution as soon as found; RRT: its solution at the end)
//   {"event":"progress","t":s,"nodes":n}    every `slice` seconds: the tree's size
//   {"event":"done","t":s,"nodes":n,"solved":0|1,"wall":s,"cpu":s,"paused":s}
// t is seconds since planning started, of the budget's clock: process CPU time with the
// input line "clock_cpu 1", else wall time, less the time of this output
// ("paused"); done also gives both clocks' seconds of the whole solve. One solve() call
// runs the whole budget. Python re-scores every solution with its own evaluator.
//
// Setup. State = [positions (d), velocities (d), accumulated cost] in a RealVectorStateSpace
// whose distance ignores the last component: the accumulated cost J = sum d (1 + u'Ru)
// (kinorrt's objective) rides along in the state, so the optimization objective's motionCost
// (which OMPL 1.5's control SST calls with the two end states of an edge) is exactly the
// edge's time + control energy. The propagator integrates the double integrator exactly under
// piecewise-constant acceleration and adds the edge cost. Validity: domain, velocity bounds,
// inflated spheres, rounded boxes and polytopes (a.p < b on every face: inside) with the same
// formulas as kinorrt.world.geometry.World.
// Goal: kinorrt's goal region (free components ignored) grown by a ball of radius
// goal_threshold in the constrained components.
#include <ompl/base/Goal.h>
#include <ompl/base/goals/GoalRegion.h>
#include <ompl/base/OptimizationObjective.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/control/SimpleSetup.h>
#include <ompl/control/spaces/RealVectorControlSpace.h>
#include <ompl/control/planners/rrt/RRT.h>
#include <ompl/control/planners/sst/SST.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <chrono>
#include <cmath>
#include <ctime>
#include <cstdio>
#include <iostream>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace ob = ompl::base;
namespace oc = ompl::control;
using Vec = std::vector<double>;

struct Input {
    std::map<std::string, Vec> v;
    std::string planner;
    const Vec &get(const std::string &k) const {
        auto it = v.find(k);
        if (it == v.end()) {
            std::cerr << "peer: missing input key " << k << "\n";
            std::exit(2);
        }
        return it->second;
    }
    double num(const std::string &k) const { return get(k).at(0); }
    bool has(const std::string &k) const { return v.count(k) > 0; }
};

static Input read_input(std::istream &in) {
    Input inp;
    std::string line;
    while (std::getline(in, line)) {
        std::istringstream ss(line);
        std::string key;
        if (!(ss >> key)) continue;
        if (key == "planner") { ss >> inp.planner; continue; }
        Vec vals;
        std::string tok;
        while (ss >> tok) vals.push_back(std::stod(tok));     // accepts inf / -inf
        auto &slot = inp.v[key];
        slot.insert(slot.end(), vals.begin(), vals.end());    // repeated keys append
    }
    return inp;
}

// Positions, velocities, cost; the distance (nearest neighbours, SST witnesses, goal ball)
// is Euclidean in positions and velocities only.
class DiStateSpace : public ob::RealVectorStateSpace {
public:
    explicit DiStateSpace(unsigned int n) : ob::RealVectorStateSpace(n + 1), n_(n) {}
    double distance(const ob::State *a, const ob::State *b) const override {
        const double *x = a->as<StateType>()->values, *y = b->as<StateType>()->values;
        double s = 0.0;
        for (unsigned int i = 0; i < n_; ++i) s += (x[i] - y[i]) * (x[i] - y[i]);
        return std::sqrt(s);
    }
private:
    unsigned int n_;
};

struct World {
    int d = 0;
    Vec lo, hi;                 // domain with kinorrt's tolerance
    std::vector<Vec> sc;        // sphere centres
    Vec sr2;                    // squared inflated radii
    std::vector<Vec> blo, bhi;  // boxes
    Vec br;                     // rounding radii
    std::vector<std::vector<Vec>> pa;   // polytopes: unit normals per face
    std::vector<Vec> pb;                // and offsets
    bool free(const double *p) const {
        for (int j = 0; j < d; ++j)
            if (!(lo[j] <= p[j] && p[j] <= hi[j])) return false;
        for (size_t k = 0; k < sc.size(); ++k) {
            double s = 0.0;
            for (int j = 0; j < d; ++j) s += (p[j] - sc[k][j]) * (p[j] - sc[k][j]);
            if (s < sr2[k]) return false;
        }
        for (size_t k = 0; k < blo.size(); ++k) {
            double d2 = 0.0, gmax = -std::numeric_limits<double>::infinity();
            for (int j = 0; j < d; ++j) {
                double g = std::max(blo[k][j] - p[j], p[j] - bhi[k][j]);
                if (g > 0.0) d2 += g * g;
                gmax = std::max(gmax, g);
            }
            if ((d2 > 0.0 ? std::sqrt(d2) : gmax) < br[k]) return false;
        }
        for (size_t k = 0; k < pa.size(); ++k) {
            bool inside = true;
            for (size_t f = 0; f < pa[k].size() && inside; ++f) {
                double v = -pb[k][f];
                for (int j = 0; j < d; ++j) v += pa[k][f][j] * p[j];
                inside = v < 0.0;
            }
            if (inside) return false;
        }
        return true;
    }
};

// The objective: the accumulated-cost component's increase along an edge.
class AccumulatedCost : public ob::OptimizationObjective {
public:
    AccumulatedCost(const ob::SpaceInformationPtr &si, unsigned int idx)
        : ob::OptimizationObjective(si), idx_(idx) {
        description_ = "time + control energy (kinorrt)";
        setCostThreshold(ob::Cost(0.0));          // never "sufficiently short": run the budget
    }
    ob::Cost stateCost(const ob::State *) const override { return identityCost(); }
    ob::Cost motionCost(const ob::State *a, const ob::State *b) const override {
        return ob::Cost(b->as<ob::RealVectorStateSpace::StateType>()->values[idx_] -
                        a->as<ob::RealVectorStateSpace::StateType>()->values[idx_]);
    }
private:
    unsigned int idx_;
};

class RegionGoal : public ob::GoalRegion {
public:
    RegionGoal(const ob::SpaceInformationPtr &si, Vec g, Vec tol, double threshold)
        : ob::GoalRegion(si), g_(std::move(g)), tol_(std::move(tol)) { setThreshold(threshold); }
    double distanceGoal(const ob::State *st) const override {
        const double *x = st->as<ob::RealVectorStateSpace::StateType>()->values;
        double s = 0.0;
        for (size_t i = 0; i < g_.size(); ++i) {
            if (std::isinf(tol_[i])) continue;
            double e = std::max(std::fabs(x[i] - g_[i]) - tol_[i], 0.0);
            s += e * e;
        }
        return std::sqrt(s);
    }
private:
    Vec g_, tol_;
};

static void print_vec(std::ostream &o, const double *x, size_t n) {
    o << "[";
    for (size_t i = 0; i < n; ++i) o << (i ? "," : "") << x[i];
    o << "]";
}

// OMPL's planners with read access to what they keep protected: the tree's size (O(1), for
// the progress rows) and SST's best solution (its cost; states goal first, the control and
// steps of each segment), updated together when SST finds a cheaper solution.
class PeerSST : public oc::SST {
public:
    using oc::SST::SST;
    std::size_t motions() const { return nn_ ? nn_->size() : 0; }
    const std::vector<ob::State *> &best_states() const { return prevSolution_; }
    const std::vector<oc::Control *> &best_controls() const { return prevSolutionControls_; }
    const std::vector<unsigned> &best_steps() const { return prevSolutionSteps_; }
    double best_cost() const { return prevSolutionCost_.value(); }   // inf: none yet
};

class PeerRRT : public oc::RRT {
public:
    using oc::RRT::RRT;
    std::size_t motions() const { return nn_ ? nn_->size() : 0; }
};

// One solution: states start first, one control and duration per segment.
static void print_solution(std::ostream &o, double t, double cost,
                           const std::vector<const double *> &states,
                           const std::vector<const double *> &controls, const Vec &durations,
                           int n, int d) {
    o << "{\"event\":\"solution\",\"t\":" << t << ",\"exact\":1,\"cost\":" << cost
      << ",\"states\":[";
    for (size_t i = 0; i < states.size(); ++i) {
        if (i) o << ",";
        print_vec(o, states[i], n);
    }
    o << "],\"controls\":[";
    for (size_t i = 0; i < controls.size(); ++i) {
        if (i) o << ",";
        print_vec(o, controls[i], d);
    }
    o << "],\"durations\":[";
    for (size_t i = 0; i < durations.size(); ++i) o << (i ? "," : "") << durations[i];
    o << "]}\n";
    o.flush();
}

int main() {
    std::ios::sync_with_stdio(false);
    std::cout.precision(17);
    Input in = read_input(std::cin);
    const int n = static_cast<int>(in.num("n")), d = n / 2;
    const Vec &pos = in.get("pos"), &vel = in.get("vel");
    const Vec &vmax = in.get("vmax"), &amax = in.get("amax"), &R = in.get("R");
    World w;
    w.d = d;
    w.lo = in.get("domain_lower");
    w.hi = in.get("domain_upper");
    if (in.has("sphere")) {          // rows of d + 1: centre, inflated radius
        const Vec &s = in.get("sphere");
        for (size_t k = 0; k + d < s.size() + 0; k += d + 1) {
            w.sc.emplace_back(s.begin() + k, s.begin() + k + d);
            double r = std::max(s[k + d], 0.0);
            w.sr2.push_back(r * r);
        }
    }
    if (in.has("box")) {             // rows of 2 d + 1: lo, hi, rounding radius
        const Vec &b = in.get("box");
        for (size_t k = 0; k + 2 * d < b.size(); k += 2 * d + 1) {
            w.blo.emplace_back(b.begin() + k, b.begin() + k + d);
            w.bhi.emplace_back(b.begin() + k + d, b.begin() + k + 2 * d);
            w.br.push_back(b[k + 2 * d]);
        }
    }
    if (in.has("polytope")) {        // per polytope: face count F, then F rows of d + 1
        const Vec &q = in.get("polytope");
        for (size_t k = 0; k < q.size();) {
            const size_t F = static_cast<size_t>(q[k++]);
            std::vector<Vec> A;
            Vec b;
            for (size_t f = 0; f < F; ++f, k += d + 1) {
                A.emplace_back(q.begin() + k, q.begin() + k + d);
                b.push_back(q[k + d]);
            }
            w.pa.push_back(A);
            w.pb.push_back(b);
        }
    }
    ompl::msg::setLogLevel(ompl::msg::LOG_ERROR);
    ompl::RNG::setSeed(static_cast<std::uint_fast32_t>(in.num("seed")));

    auto space = std::make_shared<DiStateSpace>(n);
    ob::RealVectorBounds sb(n + 1);
    for (int j = 0; j < d; ++j) {
        sb.setLow(pos[j], w.lo[j]);
        sb.setHigh(pos[j], w.hi[j]);
        sb.setLow(vel[j], -vmax[j]);
        sb.setHigh(vel[j], vmax[j]);
    }
    sb.setLow(n, 0.0);
    sb.setHigh(n, 1e12);
    space->setBounds(sb);
    auto cspace = std::make_shared<oc::RealVectorControlSpace>(space, d);
    ob::RealVectorBounds cb(d);
    for (int j = 0; j < d; ++j) {
        cb.setLow(j, -amax[j]);
        cb.setHigh(j, amax[j]);
    }
    cspace->setBounds(cb);
    oc::SimpleSetup ss(cspace);
    oc::SpaceInformationPtr si = ss.getSpaceInformation();

    std::vector<int> P(pos.begin(), pos.end()), V(vel.begin(), vel.end());
    ss.setStateValidityChecker([&](const ob::State *s) {
        const double *x = s->as<ob::RealVectorStateSpace::StateType>()->values;
        double p[16];
        for (int j = 0; j < d; ++j) {
            if (std::fabs(x[V[j]]) > vmax[j]) return false;
            p[j] = x[P[j]];
        }
        return w.free(p);
    });
    ss.setStatePropagator([&](const ob::State *s, const oc::Control *c, const double t,
                              ob::State *r) {
        const double *x = s->as<ob::RealVectorStateSpace::StateType>()->values;
        const double *u = c->as<oc::RealVectorControlSpace::ControlType>()->values;
        double *y = r->as<ob::RealVectorStateSpace::StateType>()->values;
        double energy = 0.0;
        for (int i = 0; i < d; ++i)
            for (int j = 0; j < d; ++j) energy += u[i] * R[i * d + j] * u[j];
        for (int j = 0; j < d; ++j) {
            y[P[j]] = x[P[j]] + x[V[j]] * t + 0.5 * u[j] * t * t;
            y[V[j]] = x[V[j]] + u[j] * t;
        }
        y[n] = x[n] + t * (1.0 + energy);
    });
    si->setPropagationStepSize(in.num("step"));
    si->setMinMaxControlDuration(static_cast<unsigned>(in.get("control_steps")[0]),
                                 static_cast<unsigned>(in.get("control_steps")[1]));

    ob::ScopedState<> start(space), goal(space);
    const Vec &x0 = in.get("start"), &xg = in.get("goal");
    for (int i = 0; i < n; ++i) {
        start[i] = x0[i];
        goal[i] = xg[i];
    }
    start[n] = 0.0;
    goal[n] = 0.0;
    ss.setStartState(start);
    auto g = std::make_shared<RegionGoal>(si, xg, in.get("goal_tolerance"), in.num("goal_threshold"));
    ss.setGoal(g);
    auto opt = std::make_shared<AccumulatedCost>(si, n);
    ss.setOptimizationObjective(opt);

    const bool sst = in.planner == "sst";
    ob::PlannerPtr planner;
    std::shared_ptr<PeerSST> psst;
    std::shared_ptr<PeerRRT> prrt;
    if (sst) {
        psst = std::make_shared<PeerSST>(si);
        psst->setSelectionRadius(in.num("selection_radius"));
        psst->setPruningRadius(in.num("pruning_radius"));
        psst->setGoalBias(in.num("goal_bias"));
        planner = psst;
    } else if (in.planner == "rrt") {
        prrt = std::make_shared<PeerRRT>(si);
        prrt->setGoalBias(in.num("goal_bias"));
        planner = prrt;
    } else {
        std::cerr << "peer: planner must be sst or rrt, got '" << in.planner << "'\n";
        return 2;
    }
    ss.setPlanner(planner);
    ss.setup();
    auto motions = [&] { return sst ? psst->motions() : prrt->motions(); };
    const double dt = in.num("step");

    // the clock of the time budget and of every t: this process's CPU time (clock_cpu 1,
    // CLOCK_PROCESS_CPUTIME_ID: a fair budget on a loaded machine) or steady wall time
    const bool cpu_clock = in.has("clock_cpu") && in.num("clock_cpu") != 0.0;
    auto wall_now = [] {
        return std::chrono::duration<double>(
            std::chrono::steady_clock::now().time_since_epoch()).count();
    };
    auto cpu_now = [] {
        timespec ts;
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
        return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
    };
    auto now = [&] { return cpu_clock ? cpu_now() : wall_now(); };
    const double t0 = now(), wall0 = wall_now(), cpu0 = cpu_now();
    // the benchmark's own output (progress rows, solutions) is not planning: its time is
    // taken off the clock
    double paused = 0.0;
    auto since = [&] { return now() - t0 - paused; };
    bool solved = false;
    // SST: every improved solution, written as soon as SST has it (OMPL 1.5's control SST has
    // no intermediate-solution callback: the termination condition, evaluated before every
    // iteration, reads SST's best cost and path)
    double emitted = std::numeric_limits<double>::infinity();
    auto emit_best = [&](double t) {
        const auto &S = psst->best_states();        // goal first
        const auto &U = psst->best_controls();
        const auto &K = psst->best_steps();
        std::vector<const double *> states, controls;
        Vec durations;
        for (size_t i = S.size(); i-- > 0;) {
            states.push_back(S[i]->as<ob::RealVectorStateSpace::StateType>()->values);
            if (i >= 1) {
                controls.push_back(U[i - 1]->as<oc::RealVectorControlSpace::ControlType>()->values);
                durations.push_back(K[i - 1] * dt);
            }
        }
        std::cout << "{\"event\":\"improved\",\"t\":" << t << ",\"cost\":" << emitted << "}\n";
        print_solution(std::cout, t, emitted, states, controls, durations, n, d);
        solved = true;
    };
    // one solve for the whole budget (as an OMPL user calls it); the termination condition
    // also writes a progress row (the tree's size) every `slice` seconds
    const double budget = in.num("time"), slice = in.num("slice");
    double next_row = slice;
    planner->solve(ob::PlannerTerminationCondition([&] {
        const double t = since();
        if (sst && psst->best_cost() < emitted) {
            const double b0 = now();
            emitted = psst->best_cost();
            emit_best(t);
            paused += now() - b0;
        }
        if (t >= next_row) {
            const double b0 = now();
            std::cout << "{\"event\":\"progress\",\"t\":" << t << ",\"nodes\":" << motions()
                      << "}\n";
            next_row = (std::floor(t / slice) + 1.0) * slice;
            paused += now() - b0;
        }
        return t >= budget;
    }));
    const double t_end = since();
    std::cout << "{\"event\":\"progress\",\"t\":" << t_end << ",\"nodes\":" << motions()
              << "}\n";
    auto pdef = ss.getProblemDefinition();
    if (!sst && pdef->hasExactSolution()) {      // control RRT: its first solution ends it
        auto &path = *pdef->getSolutionPath()->as<oc::PathControl>();
        const size_t k = path.getControlCount();
        std::vector<const double *> states, controls;
        Vec durations;
        for (size_t i = 0; i <= k; ++i)
            states.push_back(path.getState(i)->as<ob::RealVectorStateSpace::StateType>()->values);
        for (size_t i = 0; i < k; ++i) {
            controls.push_back(path.getControl(i)->as<oc::RealVectorControlSpace::ControlType>()->values);
            durations.push_back(path.getControlDuration(i));
        }
        print_solution(std::cout, t_end, states.back()[n], states, controls, durations, n, d);
        solved = true;
    }
    std::cout << "{\"event\":\"done\",\"t\":" << t_end << ",\"nodes\":" << motions()
              << ",\"solved\":" << (solved ? 1 : 0) << ",\"wall\":" << wall_now() - wall0
              << ",\"cpu\":" << cpu_now() - cpu0 << ",\"paused\":" << paused << "}\n";
    std::cout.flush();
    return 0;
}
