// Replacements for three functions of libsumo (SUMO 1.15, Debian's libsumocpp.so) that leak on
// every Simulation::load and loadState, so that a process running many episodes keeps a bounded
// heap (issue #20's soak: the evaluator grew 147 → 162 MB in an hour, ~5.5 KB per episode start,
// measured with heaptrack and tests/bench/sim_memory_bench):
//  - StringUtils::transcodeToLocal returns `myLCPTranscoder->transcode(...)`, a char buffer the
//    caller owns, as a std::string and never releases it: one leaked file name per call, ~50
//    calls per episode start (FileHelpers::isReadable/isDirectory, SUMOSAXReader::parseFirst of
//    the net, route and state files);
//  - the same for StringUtils::transcodeFromLocal (an XMLCh buffer), and the LCP transcoder
//    itself (an ICU converter) is made anew after every close (resetTranscoder) and never deleted;
//  - OptionsCont::addCallExample appends the --help examples to a list that OptionsCont::clear()
//    keeps, so every load adds them again.
// Our definitions (sumo_leaks.cc) take the place of libsumocpp.so's own: the library calls them
// through its PLT, and rdar_sim_sumo's link options export them from every executable that links
// it (the dynamic linker then binds the library's calls to the executable's copy). The two
// transcoders return their argument: file names on Linux are bytes, the project's are UTF-8, and
// under a UTF-8 locale (C.UTF-8 here) SUMO's conversion is the identity anyway; call examples are
// only printed by SUMO's --help, which libsumo never shows.
#pragma once

namespace rdar::sim {

// Whether libsumo's calls reach the replacements in this process (the executable exports them
// and the dynamic linker resolves the library's references to them); false means the leaks are
// back, e.g. in an executable linked without rdar_sim_sumo's link options. SumoSimulator::Create
// warns once when false.
bool SumoLeakFixesActive();

}  // namespace rdar::sim
