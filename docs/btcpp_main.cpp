// Load a tree exported by `ltlfbt compile MISSION --format btcpp` with stock
// BehaviorTree.CPP 4 and tick it (docs/btcpp.md).
//
//   btcpp_main TREE.xml ACTION...      one tick per line of stdin, "name=0|1 ..." (the
//                                      propositions); prints the root status per tick
//   btcpp_main --xsd ACTION...         the XSD of writeTreeXSD for these actions
//
// build: g++ -std=c++17 btcpp_main.cpp -lbehaviortree_cpp -o btcpp_main
#include <behaviortree_cpp/bt_factory.h>
#include <behaviortree_cpp/xml_parsing.h>

#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

// A robot action as ltlfbt expects it: started when its α starts, halted when α ends.
// Its return status is not read (α succeeds by its postcondition, fails at T_TaskMax),
// so it only has to keep RUNNING while it works.
class RobotAction : public BT::StatefulActionNode
{
public:
  RobotAction(const std::string& name, const BT::NodeConfig& config)
    : BT::StatefulActionNode(name, config)
  {}
  static BT::PortsList providedPorts() { return {}; }
  BT::NodeStatus onStart() override
  {
    std::cout << "start " << name() << "\n";  // send the goal to the robot here
    return BT::NodeStatus::RUNNING;
  }
  BT::NodeStatus onRunning() override { return BT::NodeStatus::RUNNING; }
  void onHalted() override { std::cout << "halt " << name() << "\n"; }  // cancel it here
};

int main(int argc, char** argv)
{
  if(argc < 2)
  {
    std::cerr << "usage: btcpp_main TREE.xml ACTION... | --xsd ACTION...\n";
    return 2;
  }
  BT::BehaviorTreeFactory factory;
  for(int i = 2; i < argc; i++)
  {
    factory.registerNodeType<RobotAction>(argv[i]);
  }
  if(std::string(argv[1]) == "--xsd")
  {
    std::cout << BT::writeTreeXSD(factory);
    return 0;
  }
  auto blackboard = BT::Blackboard::create();
  std::ifstream file(argv[1]);
  std::stringstream xml;
  xml << file.rdbuf();
  auto tree = factory.createTreeFromText(xml.str(), blackboard);
  std::string line;
  while(std::getline(std::cin, line))
  {
    std::istringstream words(line);
    std::string word;
    while(words >> word)  // the propositions of this tick, before the tick
    {
      auto eq = word.find('=');
      blackboard->set<bool>(word.substr(0, eq), word.substr(eq + 1) == "1");
    }
    BT::NodeStatus status = tree.tickOnce();
    std::cout << BT::toStr(status) << "\n" << std::flush;
  }
  return 0;
}
